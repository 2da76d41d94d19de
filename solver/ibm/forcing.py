"""Multi-direct forcing of one step (Luo et al. 2007; Breugem 2012; Kempe & Froehlich 2012):
interpolation and spreading passes on the slots, in parallel over the whole suspension.

Before a fluid step, with the pre-collision density and momentum ``rho, j`` of the stencil nodes,
``u = (j + g/2) / rho`` (Guo velocity with the uniform body force g only). Then ``n_iter`` passes:
interpolate ``U_m = sum W u`` and ``rho_m = sum W rho`` at the markers, take the force per unit
volume ``dF_m = 2 rho_m (U_d - U_m)``, spread ``dF(x) = sum_m W dF_m dV``, add it to the node force
and update ``u(x) += dF(x) / (2 rho(x))``. The factor 2: with Guo forcing a node force F shifts
this step's velocity by F/(2 rho), so 2 rho (U_d - U) is what moves an isolated node onto U_d. The
kernel spreads it over neighbouring nodes, so a pass removes only part of the slip (about half for
a shell of markers one spacing apart); the passes remove the rest geometrically.

Warm start (default): the passes start from the marker forces of the previous step (markers keep
their identity from step to step), so each step only corrects the change. At steady state the
marker slip then goes to zero whatever ``n_iter`` is: the boundary is the converged no-slip
surface, the drag does not depend on the path by which the forcing was reached (prescribed or
free motion), and the calibration does not depend on ``n_iter``. Without it (``warm_start=False``)
the slip left after ``n_iter`` passes (11% of the velocity scale with 3 passes) leaks through the
shell, and a free sphere sees a drag a few percent different from a held one.

How the work is laid out (docs/performance-coupling.md has the measurements): interpolation and
spreading work on the 4-wide (x, y, z, h) slots with explicit vector instructions
(``solver/jit.py``), with the separable stencil weights of ``setup.py`` reused by every pass.
Clusters of spheres that may share stencil nodes (``clusters.py``) run each whole on one worker
(:func:`cluster_step`), on data that stays in cache, taken largest first from a shared work
queue. A cluster too large for that (at a = 3 the spheres' reach joins most of a dense
suspension into one; ``IBM.SPLIT_SHARE``) is forced by all workers together: within a pass the
work is Jacobi across spheres (every interpolation before any spreading), so it runs in phases
separated by barriers (:func:`forcing`). Its z planes are cut into one slab per worker
(:func:`plan_owners`): a worker does the per-sphere and per-agglomerate work of the agglomerates
centred in its slab, in sphere order, and the spreading by owner-computes: it walks every sphere
whose box reaches its slab, in global order, and writes only the stencil rows of its own
planes, so every node sums its contributions in the same order (sphere by sphere, marker by
marker) at any thread count, without atomics; the spheres' inner fractions go onto the slots
the same way. Which worker computes what never enters the arithmetic: the results are bitwise
the same at any thread count and share-out (tested at 1, 2 and 3 threads).

The inner fluid's part of the loads of each pass is the node force on each sphere's inner cells
(``bodies.apply_loads``, over the compact list of ``setup.inner_cells``), which holds the spread
forces of the sphere's own markers and of every neighbour's that reach its cells; the share of
a marker's spread force outside the spheres (the added mass of the body solve) comes from the
inner fractions summed on the slots. Both were per-marker sums before (own inner shares, plus
"cross entries" for the neighbours' markers): the same values to round-off, measured 6e-14
relative after four coupled steps (docs/performance-coupling.md).
"""
import math

import numba
import numpy as np

from .. import jit
from ..jit import prange, take_next, vfma, vspread
from .bodies import (add_force_moment, add_solve_terms, apply_loads, assemble_body, marker_increment, push_body,
                     solve_body)
from .clusters import group
from .delta import combine3
from .footprints import padded_index
from .setup import add_alpha, fill_box, inner_cells, marker_stencils, no_inner_cells


@jit.inline
def _stencil_row(W, m, t0, B, S1, cc, bb):
    """Row (cc, bb) of the stencil of marker m (box-local origin t0, width S1): the weight
    w_z w_y and the box index of its first node."""
    return W[m, 2 * S1 + cc] * W[m, S1 + bb], t0 + (cc * B + bb) * B


@jit.inline
def _gather3(Uf, Tb, W, m, t0, B):
    """Roma kernel: sum over the 27 stencil nodes of w * U (4-tuple). Three accumulators (one
    per x-offset, weighted by wx at the end) keep the FMA chains short."""
    z4 = (0.0, 0.0, 0.0, 0.0)
    a0 = z4
    a1 = z4
    a2 = z4
    u4 = np.uint64(4)
    for cc in range(3):
        for bb in range(3):
            wzy, r = _stencil_row(W, m, t0, B, 3, cc, bb)
            r = np.uint64(r)
            a0 = vfma(a0, wzy, Uf, np.uint64(Tb[r]) * u4)
            a1 = vfma(a1, wzy, Uf, np.uint64(Tb[r + np.uint64(1)]) * u4)
            a2 = vfma(a2, wzy, Uf, np.uint64(Tb[r + np.uint64(2)]) * u4)
    return combine3(a0, a1, a2, W[m, 0], W[m, 1], W[m, 2])


@jit.inline
def _gather_any(Uf, Tb, W, m, t0, B, S1):
    """Any kernel: sum over the S1^3 stencil nodes of w * U (4-tuple)."""
    acc = (0.0, 0.0, 0.0, 0.0)
    for cc in range(S1):
        for bb in range(S1):
            wzy, r = _stencil_row(W, m, t0, B, S1, cc, bb)
            for a in range(S1):
                acc = vfma(acc, wzy * W[m, a], Uf, np.int64(Tb[r + a]) * 4)
    return acc


@jit.inline
def _scatter_rows(Uf, Tb, W, m, t0, B, S1, zo, t, f4):
    """U += w h f at the stencil nodes of marker m (box-local origin t0, width S1) that lie in the
    box planes dz with ``zo[dz] == t`` (the planes worker t owns; ``t`` < 0: every plane, no
    test)."""
    bz = t0 // (B * B) if t >= 0 else 0
    for cc in range(S1):
        if t >= 0 and zo[bz + cc] != t:
            continue
        for bb in range(S1):
            wzy, r = _stencil_row(W, m, t0, B, S1, cc, bb)
            if S1 == 3:
                ru = np.uint64(r)
                u4 = np.uint64(4)
                vspread(Uf, np.uint64(Tb[ru]) * u4, wzy * W[m, 0], f4)
                vspread(Uf, np.uint64(Tb[ru + np.uint64(1)]) * u4, wzy * W[m, 1], f4)
                vspread(Uf, np.uint64(Tb[ru + np.uint64(2)]) * u4, wzy * W[m, 2], f4)
            else:
                for a in range(S1):
                    vspread(Uf, np.int64(Tb[r + a]) * 4, wzy * W[m, a], f4)


@jit.kernel
def interp_sphere(i, B, Tb, Uf, target, want_slip, first, prm, mk, ps):
    """Interpolate the velocity at the markers of sphere i (box side B, box -> slot map ``Tb``,
    flat slot velocities ``Uf``), slip e = U_d - U_m (``target`` = (V, W): U_d = V + W x off;
    its size into ``mk.slip`` with ``want_slip``); for implicit coupling the right-hand side sums
    of the body solve, ps.esum[i] = (sum c e, sum c off x e) with c = 2 rho_m beta dV, and on the
    ``first`` pass the matrix sums ps.csum[i] = (sum c, sum c off, sum c off off^T (xx, yy, zz,
    xy, xz, yz))."""
    offs, W, T0, e, slip, rm, beta = mk.offs, mk.W, mk.T0, mk.e, mk.slip, mk.rm, mk.beta
    kid, implicit, dV = prm.kid, prm.implicit, prm.dV
    esum, csum = ps.esum, ps.csum
    V0, V1, V2, W0, W1, W2 = target
    NL = offs.shape[0]
    S1 = 3 if kid == 0 else 4
    es = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # right-hand side sums
    cs = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # matrix sums
    for j in range(NL):
        m = i * NL + j
        ox, oy, oz = offs[j, 0], offs[j, 1], offs[j, 2]
        if kid == 0:
            acc = _gather3(Uf, Tb, W, m, T0[m], B)
        else:
            acc = _gather_any(Uf, Tb, W, m, T0[m], B, S1)
        ex = V0 + W1 * oz - W2 * oy - acc[0]
        ey = V1 + W2 * ox - W0 * oz - acc[1]
        ez = V2 + W0 * oy - W1 * ox - acc[2]
        e[m, 0] = ex
        e[m, 1] = ey
        e[m, 2] = ez
        if want_slip:
            slip[m] = math.sqrt(ex * ex + ey * ey + ez * ez)
        if implicit:
            es, cs = add_solve_terms(es, cs, 2.0 * rm[m] * beta[m] * dV, ox, oy, oz, ex, ey, ez, first)
    if implicit:
        for k in range(6):
            esum[i, k] = es[k]
        if first:
            for k in range(10):
                csum[i, k] = cs[k]


@jit.kernel
def marker_forces(i, warm, X, arm, prm, mk, ps, dFm):
    """This pass's force increments dF of the markers of sphere i into ``dFm`` (M, 3), added to
    ``mk.Fm`` (``warm``: the previous step's marker forces Fm0; else 2 rho_m (e + the body's
    response ``X`` (6,) at the marker, arm ``arm`` + offset)). ps.sums[i]: (sum dF, sum off x dF)
    for the load increments. The spreading is :func:`spread_owned`."""
    offs, rm, e, Fm0, Fm = mk.offs, mk.rm, mk.e, mk.Fm0, mk.Fm
    sums = ps.sums
    ax, ay, az = arm
    NL = offs.shape[0]
    own = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # sum dF, sum off x dF
    for j in range(NL):
        m = i * NL + j
        ox, oy, oz = offs[j, 0], offs[j, 1], offs[j, 2]
        if warm:
            fx, fy, fz = Fm0[m, 0], Fm0[m, 1], Fm0[m, 2]
            Fm[m, 0], Fm[m, 1], Fm[m, 2] = fx, fy, fz
        else:
            fx, fy, fz = marker_increment(2.0 * rm[m], e[m, 0], e[m, 1], e[m, 2], X, ax + ox, ay + oy, az + oz)
            Fm[m, 0] += fx
            Fm[m, 1] += fy
            Fm[m, 2] += fz
        dFm[m, 0] = fx
        dFm[m, 1] = fy
        dFm[m, 2] = fz
        own = add_force_moment(own, (1.0, ox, oy, oz), fx, fy, fz)
    sums[i, 0], sums[i, 1], sums[i, 2], sums[i, 3], sums[i, 4], sums[i, 5] = own


@jit.kernel
def spread_owned(i, t, B, Tb, Uf, zo, prm, mk, dFm):
    """Owner-computes spreading: the increments ``dFm`` of the markers of sphere i into the
    node velocities, U += w dF dV h, at the stencil nodes of the box planes that worker t owns
    (``zo[dz] == t``, sphere i's row of ``Owners.zown``), marker by marker."""
    W, T0 = mk.W, mk.T0
    dV = prm.dV
    NL = mk.offs.shape[0]
    S1 = 3 if prm.kid == 0 else 4
    owner = -1  # -1 while worker t owns every plane of the box: then no plane test per marker
    for dz in range(B):
        if zo[dz] != t:
            owner = t
    for j in range(NL):
        m = i * NL + j
        f4 = (dV * dFm[m, 0], dV * dFm[m, 1], dV * dFm[m, 2], 0.0)
        _scatter_rows(Uf, Tb, W, m, T0[m], B, S1, zo, owner, f4)


@jit.kernel
def plan_owners(c, o, B, nz, per_z, nwork, implicit, sph_agg, big, ow):
    """Fill ``ow`` (:class:`state.Owners`) for spheres at ``c`` with box origins ``o``, of which
    those of ``big`` (ascending) are forced in parallel phases: their units (their agglomerates
    ``sph_agg`` with ``implicit``, else the spheres), the padded planes 1..nz cut into ``nwork``
    slabs of consecutive planes holding about 1 / nwork of the units' first centres each, the
    units of each worker (by the slab of their first sphere's centre), the worker of every
    sphere, and the worker of every plane of every box (``per_z``: z periodic, planes wrapped;
    the other spheres' planes get worker 0: one worker spreads all of them). Returns the number
    of units."""
    nsph = c.shape[0]
    nbig = big.size
    home_first, home_list, home_of, zown, unit_first, _ = ow
    nunit = 0
    for s in range(nbig):
        if not implicit or s == 0 or sph_agg[big[s]] != sph_agg[big[s - 1]]:
            unit_first[nunit] = s
            nunit += 1
    unit_first[nunit] = nbig
    plane = np.empty(nunit, dtype=np.int64)
    cnt = np.zeros(nz + 2, dtype=np.int64)
    for u in range(nunit):
        p, inside = padded_index(int(math.floor(c[big[unit_first[u]], 2] + 0.5)), nz, per_z)
        plane[u] = min(max(p, 1), nz)
        cnt[plane[u]] += 1
    slab = np.full(nz + 2, -1, dtype=np.int64)
    before = 0
    for p in range(1, nz + 1):
        slab[p] = min(nwork - 1, (before * nwork) // max(nunit, 1))
        before += cnt[p]
    for i in range(nsph):
        home_of[i] = -1
        for dz in range(B):
            pz, ok = padded_index(o[i, 2] + dz, nz, per_z)
            zown[i, dz] = 0 if ok else -1
    lab = np.empty(nunit, dtype=np.int64)
    for u in range(nunit):
        lab[u] = slab[plane[u]]
        for s in range(unit_first[u], unit_first[u + 1]):
            home_of[big[s]] = lab[u]
    for s in range(nbig):
        i = big[s]
        for dz in range(B):
            if zown[i, dz] == 0:
                pz, ok = padded_index(o[i, 2] + dz, nz, per_z)
                zown[i, dz] = slab[pz]
    group(lab, nwork, home_first, home_list)
    return nunit


@jit.inline
def _target(i, prm, sph, bd):
    """The velocity the markers of sphere i are driven to, (V, W) with U_d = V + W x off: the
    end-of-step velocity of its agglomerate (implicit coupling) or the prescribed one."""
    if prm.implicit:
        a = bd.sph_agg[i]
        W0, W1, W2 = bd.wa[a, 0], bd.wa[a, 1], bd.wa[a, 2]
        V0 = bd.va[a, 0] + W1 * bd.arm[i, 2] - W2 * bd.arm[i, 1]
        V1 = bd.va[a, 1] + W2 * bd.arm[i, 0] - W0 * bd.arm[i, 2]
        V2 = bd.va[a, 2] + W0 * bd.arm[i, 1] - W1 * bd.arm[i, 0]
    else:
        W0, W1, W2 = sph.w[i, 0], sph.w[i, 1], sph.w[i, 2]
        V0, V1, V2 = sph.v[i, 0], sph.v[i, 1], sph.v[i, 2]
    return V0, V1, V2, W0, W1, W2


@jit.kernel
def _start_loads(i, prm, inn, bd, loads):
    """Sphere i's loads before the passes: the explicit part of the inner-fluid correction
    (P0 - P_prev, L0 - L_prev), and its effect on its body."""
    Fsph, Tsph, Fibm, Tibm, Fin, Tin = loads
    prev = prm.inner and prm.have_prev
    for k in range(3):
        Fsph[i, k] = inn.P0[i, k] - inn.Pp[i, k] if prev else 0.0
        Tsph[i, k] = inn.L0[i, k] - inn.Lp[i, k] if prev else 0.0
        Fibm[i, k] = 0.0
        Tibm[i, k] = 0.0
        Fin[i, k] = 0.0
        Tin[i, k] = 0.0
    if prm.implicit:
        push_body(bd, i, Fsph[i, 0], Fsph[i, 1], Fsph[i, 2], Tsph[i, 0], Tsph[i, 1], Tsph[i, 2])


@jit.kernel
def _forces_of(i, it, prm, bd, mk, ps):
    """The marker force increments of sphere i in pass ``it`` (:func:`marker_forces`; pass -1:
    the warm start) into ``mk.dFm[it & 1]`` (two buffers: a unit's load increments of pass
    it - 1 read its neighbours' increments while they compute those of pass it)."""
    X = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # the body's response (implicit coupling, not the warm start)
    arm = (0.0, 0.0, 0.0)
    if prm.implicit and it >= 0:
        a = bd.sph_agg[i]
        xs = bd.xs
        X = (xs[a, 0], xs[a, 1], xs[a, 2], xs[a, 3], xs[a, 4], xs[a, 5])
        arm = (bd.arm[i, 0], bd.arm[i, 1], bd.arm[i, 2])
    marker_forces(i, it < 0, X, arm, prm, mk, ps, mk.dFm[it & 1])


@jit.kernel
def _setup_alpha(i, sph, fp, nodes, prm, inn, cells):
    """Sphere i's inner cells and inner momentum (``setup.inner_cells``), or none without the
    lattice inner fluid."""
    if prm.inner:
        inner_cells(i, sph, fp, nodes, prm, inn, cells)
    else:
        no_inner_cells(i, inn, cells)


@jit.kernel
def _setup_stencils(i, sph, fp, nodes, prm, box, mk):
    """Sphere i's footprint box (``setup.fill_box``, after every sphere's inner fractions are on
    the slots) and its markers' stencils (``setup.marker_stencils``); without warm start zero
    marker forces. Writes only sphere i's entries."""
    B = fp.xa.shape[1]
    fill_box(i, fp, nodes, box)
    marker_stencils(i, sph.c, fp.o, B, prm, mk, box)
    if not prm.warm:
        NL = mk.offs.shape[0]
        for m in range(i * NL, (i + 1) * NL):
            mk.Fm[m, 0] = 0.0
            mk.Fm[m, 1] = 0.0
            mk.Fm[m, 2] = 0.0


@jit.kernel
def _solve(a, it, bd, ps):
    """Agglomerate a's body response of pass ``it`` (its matrix assembled on the first pass)."""
    if it == 0:
        assemble_body(a, bd, ps.csum)
    solve_body(a, bd, ps.esum)


@jit.kernel
def cluster_step(members, Uf, sph, fp, nodes, prm, box, cells, mk, inn, bd, ps, loads, zown):
    """The whole forcing of one cluster (spheres ``members``, that share no stencil node and no
    inner cell with the others) on one thread, on data that stays in cache: inner cells and
    their fractions on the slots, stencils, start loads, warm start and passes as in
    :func:`forcing`, sphere after sphere in member order (``zown``: the spheres' planes, all of
    worker 0)."""
    B = fp.xa.shape[1]
    every = np.int64(-1)  # every plane (a runtime value: add_alpha is compiled once)
    worker0 = np.int64(0)
    for i in members:
        _setup_alpha(i, sph, fp, nodes, prm, inn, cells)
        add_alpha(i, every, zown[i], cells, nodes.A)
    for i in members:
        _setup_stencils(i, sph, fp, nodes, prm, box, mk)
    for i in members:
        _start_loads(i, prm, inn, bd, loads)
    n_iter = prm.n_iter
    for it in range(-1 if prm.warm else 0, n_iter + 1):
        if it >= 0:
            want_slip = it == n_iter or (it == n_iter - 1 and not prm.final_slip)
            for i in members:
                interp_sphere(i, B, fp.Tbox[i], Uf, _target(i, prm, sph, bd), want_slip, it == 0, prm, mk, ps)
            if it == n_iter:
                break
            if prm.implicit:
                for i in members:
                    a = bd.sph_agg[i]
                    if i == bd.order[bd.first[a]]:
                        _solve(a, it, bd, ps)
        for i in members:
            _forces_of(i, it, prm, bd, mk, ps)
            spread_owned(i, worker0, B, fp.Tbox[i], Uf, zown[i], prm, mk, mk.dFm[it & 1])
        for i in members:
            apply_loads(i, prm, ps, cells, nodes, sph.c, fp.o, B, bd, loads)
        if it == n_iter - 1 and not prm.final_slip:
            break


@jit.kernel
def _alpha_slab(t, big, zown, cells, A):
    """Worker t's share of the inner fractions of the spheres ``big`` on the slots
    (owner-computes): the cells in its planes, spheres in global order."""
    for s in range(big.size):
        i = big[s]
        add_alpha(i, t, zown[i], cells, A)


@jit.kernel
def _spread_slab(t, k, big, B, Tbox, Uf, zown, prm, mk):
    """Worker t's share of the spreading of pass k (owner-computes): every sphere of ``big``
    whose box reaches its planes, in global order (:func:`spread_owned`)."""
    dFm = mk.dFm[k & 1]
    for s in range(big.size):
        i = big[s]
        zo = zown[i]
        mine = False
        for dz in range(B):
            if zo[dz] == t:
                mine = True
        if mine:
            spread_owned(i, t, B, Tbox[i], Uf, zo, prm, mk, dFm)


@jit.kernel
def _unit_pass(lo, hi, k, big, Uf, sph, fp, nodes, prm, mk, ps, cells, bd, loads):
    """The per-unit part of pass k (k = n_iter: after the last) for the spheres ``big[lo:hi]`` of
    one unit (an agglomerate, or a sphere), in sphere order: the load increments of the spreading
    before (pass k - 1, or the warm start; none before pass 0 without warm start), the
    interpolation of pass k (after the last pass only for the final slip), and before the last
    the body solve and the marker force increments of pass k."""
    B = fp.xa.shape[1]
    interp = k < prm.n_iter or prm.final_slip
    advance = k < prm.n_iter
    if prm.warm or k > 0:
        for s in range(lo, hi):
            apply_loads(big[s], prm, ps, cells, nodes, sph.c, fp.o, B, bd, loads)
    if interp:
        want_slip = k == prm.n_iter or (k == prm.n_iter - 1 and not prm.final_slip)
        for s in range(lo, hi):
            i = big[s]
            interp_sphere(i, B, fp.Tbox[i], Uf, _target(i, prm, sph, bd), want_slip, k == 0, prm, mk, ps)
    if advance:
        if prm.implicit:
            _solve(bd.sph_agg[big[lo]], k, bd, ps)
        for s in range(lo, hi):
            _forces_of(big[s], k, prm, bd, mk, ps)


@jit.parallel
def forcing(nwork, queue, ow, nunit, sph, fp, nodes, prm, scratch, cells, mk, inn, bd, ps, loads):
    """The whole multi-direct forcing of one step on ``nwork`` workers (the arguments are the
    NamedTuples of ``state.py``). The spheres ``ow.big`` (those of the clusters too large to
    leave to one worker; :func:`plan_owners` fills ``ow``, with ``nunit`` units of the load
    updates) are forced together in phases separated by barriers (each ``prange`` loop ends in
    one):

    1. per unit (agglomerate, or sphere; by its home worker, in a thread-private box): the
       inner cells (:func:`_setup_alpha`); then their fractions on the slots (:func:`_alpha_slab`:
       owner-computes, every worker into its own planes, spheres in global order); then per
       unit the footprint boxes and marker stencils (:func:`_setup_stencils`), the loads before
       the passes, with warm start the first force increments (the previous step's marker
       forces);
    2. with warm start the spreading of the first increments (:func:`_spread_slab`:
       owner-computes, spheres and markers in global order);
    3. per pass k: per unit (:func:`_unit_pass`) the load increments of the spreading before,
       the interpolation, the 6x6 solve and the force increments; then their spreading;
    4. per unit the load increments of the last spreading (and with ``final_slip`` one more
       interpolation).

    A unit's own data (its end-of-step velocities, its spheres' sums, stencils and marker
    forces) is written by its home worker only, in sphere order, so one barrier per spreading
    and per unit phase suffices.

    Then the other clusters, each whole on one worker (:func:`cluster_step`), taken in the order
    ``queue.order`` (largest first) from a shared counter ``queue.next`` (zero on entry) as soon
    as a worker is free.

    Every value is computed by exactly one worker, in an order that does not depend on which, and
    every node receives its contributions in global sphere and marker order: bitwise the same at
    any thread count and whichever clusters are forced in phases."""
    Uf = nodes.U.reshape(-1)
    home_first, home_list, home_of, zown, unit_first, big = ow
    nbig = big.size
    B = fp.xa.shape[1]
    # every store of the prange bodies is inside a kernel they call: numba 0.68 drops a store
    # ``tuple.field[i] = v`` written directly (or inlined) in a prange body. The kernels get
    # int64 workers (``np.int64(t)``; a prange index is unsigned) and no literals: each is
    # compiled once
    warm_pass = np.int64(-1)
    if nbig > 0:
        # 1. inner cells, their fractions on the slots, stencils, loads before the passes, first
        # increments (warm start)
        for t in prange(nwork):
            for h in range(home_first[t], home_first[t + 1]):
                u = home_list[h]
                for s in range(unit_first[u], unit_first[u + 1]):
                    _setup_alpha(big[s], sph, fp, nodes, prm, inn, cells)
        if prm.inner:
            for t in prange(nwork):
                _alpha_slab(np.int64(t), big, zown, cells, nodes.A)
        for t in prange(nwork):
            tid = numba.get_thread_id()
            for h in range(home_first[t], home_first[t + 1]):
                u = home_list[h]
                for s in range(unit_first[u], unit_first[u + 1]):
                    _setup_stencils(big[s], sph, fp, nodes, prm, scratch.box[tid], mk)
                for s in range(unit_first[u], unit_first[u + 1]):
                    _start_loads(big[s], prm, inn, bd, loads)
                if prm.warm:
                    for s in range(unit_first[u], unit_first[u + 1]):
                        _forces_of(big[s], warm_pass, prm, bd, mk, ps)
        # 2. spreading of the first increments
        if prm.warm:
            for t in prange(nwork):
                _spread_slab(np.int64(t), warm_pass, big, B, fp.Tbox, Uf, zown, prm, mk)
        # 3. the passes
        n_iter = prm.n_iter
        for k in range(n_iter):
            for t in prange(nwork):
                for h in range(home_first[t], home_first[t + 1]):
                    u = home_list[h]
                    _unit_pass(unit_first[u], unit_first[u + 1], k, big, Uf, sph, fp, nodes, prm, mk, ps, cells, bd,
                               loads)
            for t in prange(nwork):
                _spread_slab(np.int64(t), k, big, B, fp.Tbox, Uf, zown, prm, mk)
        # 4. the last load increments (and the final slip)
        for t in prange(nwork):
            for h in range(home_first[t], home_first[t + 1]):
                u = home_list[h]
                _unit_pass(unit_first[u], unit_first[u + 1], n_iter, big, Uf, sph, fp, nodes, prm, mk, ps, cells, bd,
                           loads)
    # the other clusters, each on one worker
    order = queue.order
    for b in prange(nwork):
        tid = numba.get_thread_id()
        for _ in range(order.size):
            cq = take_next(queue.next)
            if cq >= order.size:
                break
            cl = order[cq]
            cluster_step(queue.members[queue.first[cl]:queue.first[cl + 1]], Uf, sph, fp, nodes, prm,
                         scratch.box[tid], cells, mk, inn, bd, ps, loads, zown)
