"""Multi-direct forcing of one step (Luo et al. 2007; Breugem 2012; Kempe & Froehlich 2012):
interpolation and spreading passes on the slots, cluster by cluster.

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
Each cluster (``clusters.py``) runs its whole step (per-sphere setup, warm start, all passes, the
per-agglomerate 6x6 solves) alone, on one thread, on data that stays in cache; the slots are
numbered cluster by cluster. Threads take the clusters, largest first, from a shared work queue
(an atomic counter), each as soon as it is free. A cluster too large to share out (at a = 3 the
spheres' reach joins most of a dense suspension into one) has its per-sphere setup done first by
all threads, a few spheres at a time from a second queue; that setup writes only its own sphere's
entries, so nothing changes but who computes them. Results do not depend on the thread count or on
which thread takes which cluster (tested). Spreading needs no atomics: no two threads touch the
same node (but the dummy slot of the nodes outside the fluid, which only ever receives zeros).
"""
import math

import numba
import numpy as np

from .. import jit
from ..jit import prange, take_next, vfma, vspread
from .bodies import add_force_moment, apply_loads, assemble_body, push_body, solve_body
from .setup import cross_sphere, setup_sphere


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
    wx0, wx1, wx2 = W[m, 0], W[m, 1], W[m, 2]
    return (wx0 * a0[0] + wx1 * a1[0] + wx2 * a2[0], wx0 * a0[1] + wx1 * a1[1] + wx2 * a2[1],
            wx0 * a0[2] + wx1 * a1[2] + wx2 * a2[2], 0.0)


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
def _scatter3(Uf, Tb, W, m, t0, B, f4):
    """Roma kernel: U += w h f at the 27 stencil nodes (h = U[3] = 1 / (2 rho))."""
    wx0, wx1, wx2 = W[m, 0], W[m, 1], W[m, 2]
    u4 = np.uint64(4)
    for cc in range(3):
        for bb in range(3):
            wzy, r = _stencil_row(W, m, t0, B, 3, cc, bb)
            r = np.uint64(r)
            vspread(Uf, np.uint64(Tb[r]) * u4, wzy * wx0, f4)
            vspread(Uf, np.uint64(Tb[r + np.uint64(1)]) * u4, wzy * wx1, f4)
            vspread(Uf, np.uint64(Tb[r + np.uint64(2)]) * u4, wzy * wx2, f4)


@jit.inline
def _scatter_any(Uf, Tb, W, m, t0, B, S1, f4):
    """Any kernel: U += w h f at the S1^3 stencil nodes."""
    for cc in range(S1):
        for bb in range(S1):
            wzy, r = _stencil_row(W, m, t0, B, S1, cc, bb)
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
    e0 = e1 = e2 = t0_ = t1_ = t2_ = 0.0  # right-hand side sums
    c0 = c1 = c2 = c3 = q0 = q1 = q2 = q3 = q4 = q5 = 0.0  # matrix sums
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
            cm = 2.0 * rm[m] * beta[m] * dV
            e0 += cm * ex
            e1 += cm * ey
            e2 += cm * ez
            t0_ += cm * (oy * ez - oz * ey)
            t1_ += cm * (oz * ex - ox * ez)
            t2_ += cm * (ox * ey - oy * ex)
            if first:
                c0 += cm
                c1 += cm * ox
                c2 += cm * oy
                c3 += cm * oz
                q0 += cm * ox * ox
                q1 += cm * oy * oy
                q2 += cm * oz * oz
                q3 += cm * ox * oy
                q4 += cm * ox * oz
                q5 += cm * oy * oz
    if implicit:
        esum[i, 0], esum[i, 1], esum[i, 2] = e0, e1, e2
        esum[i, 3], esum[i, 4], esum[i, 5] = t0_, t1_, t2_
        if first:
            csum[i, 0], csum[i, 1], csum[i, 2], csum[i, 3] = c0, c1, c2, c3
            csum[i, 4], csum[i, 5], csum[i, 6] = q0, q1, q2
            csum[i, 7], csum[i, 8], csum[i, 9] = q3, q4, q5


@jit.kernel
def spread_sphere(i, warm, B, Tb, Uf, X, arm, prm, mk, ps):
    """Add this pass's force increments dF of the markers of sphere i into ``mk.Fm`` (``warm``:
    the previous step's marker forces Fm0; else 2 rho_m (e + the body's response ``X`` (6,) at
    the marker, arm ``arm`` + offset)) and spread them into the node velocities,
    U += w dF dV h. ps.sums[i]: (sum dF, sum off x dF, sum gam dF, sum gam_vec x dF) for the load
    increments."""
    offs, W, T0, rm, e, Fm0, Fm, dFm, gam = mk.offs, mk.W, mk.T0, mk.rm, mk.e, mk.Fm0, mk.Fm, mk.dFm, mk.gam
    kid, dV = prm.kid, prm.dV
    sums = ps.sums
    X0, X1, X2, X3, X4, X5 = X
    ax, ay, az = arm
    NL = offs.shape[0]
    S1 = 3 if kid == 0 else 4
    own = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # sum dF, sum off x dF
    inner = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # sum gam dF, sum gam_vec x dF
    for j in range(NL):
        m = i * NL + j
        ox, oy, oz = offs[j, 0], offs[j, 1], offs[j, 2]
        if warm:
            fx, fy, fz = Fm0[m, 0], Fm0[m, 1], Fm0[m, 2]
            Fm[m, 0], Fm[m, 1], Fm[m, 2] = fx, fy, fz
        else:
            rx = ax + ox
            ry = ay + oy
            rz = az + oz
            r2 = 2.0 * rm[m]
            fx = r2 * (e[m, 0] + X0 + X4 * rz - X5 * ry)
            fy = r2 * (e[m, 1] + X1 + X5 * rx - X3 * rz)
            fz = r2 * (e[m, 2] + X2 + X3 * ry - X4 * rx)
            Fm[m, 0] += fx
            Fm[m, 1] += fy
            Fm[m, 2] += fz
        dFm[m, 0] = fx
        dFm[m, 1] = fy
        dFm[m, 2] = fz
        own = add_force_moment(own, (1.0, ox, oy, oz), fx, fy, fz)
        inner = add_force_moment(inner, gam[m], fx, fy, fz)
        f4 = (dV * fx, dV * fy, dV * fz, 0.0)
        if kid == 0:
            _scatter3(Uf, Tb, W, m, T0[m], B, f4)
        else:
            _scatter_any(Uf, Tb, W, m, T0[m], B, S1, f4)
    sums[i, 0], sums[i, 1], sums[i, 2], sums[i, 3], sums[i, 4], sums[i, 5] = own
    sums[i, 6], sums[i, 7], sums[i, 8], sums[i, 9], sums[i, 10], sums[i, 11] = inner


@jit.inline
def _setup_one(i, sph, fp, nodes, prm, box, arow, cross, mk, inn):
    """Sphere i's setup (``setup.setup_sphere``) and, with the inner fluid, its cross entries
    (``setup.cross_sphere``, on the box just filled). Writes only sphere i's entries."""
    setup_sphere(i, sph, fp, nodes, prm, mk, box, arow, inn)
    if prm.inner:
        cross_sphere(i, sph, fp, arow, prm, box, cross, mk.offs)


@jit.kernel
def _setup_cluster(members, done, sph, fp, nodes, prm, box, arow, cross, mk, inn):
    """Per-sphere setup of the spheres ``members`` of one cluster (:func:`_setup_one`; skipped
    when ``done``: set up already, sphere by sphere, by :func:`forcing`), then the cross entries
    normalised with their markers' norms and subtracted from the markers' outside share
    ``beta`` (in member order)."""
    if not done:
        for i in members:
            _setup_one(i, sph, fp, nodes, prm, box, arow, cross, mk, inn)
    x_first, x_m, x_g = cross.x_first, cross.x_m, cross.x_g
    for i in members:
        for q in range(x_first[i], x_first[i + 1]):
            m = x_m[q]
            nm = mk.mnorm[m]
            for k in range(4):
                x_g[q, k] *= nm
            mk.beta[m] -= x_g[q, 0]


@jit.kernel
def _start_loads(members, prm, inn, bd, loads):
    """The loads of a cluster's spheres before the passes: the explicit part of the inner-fluid
    correction (P0 - P_prev, L0 - L_prev), and its effect on the bodies."""
    Fsph, Tsph, Fibm, Tibm, Fin, Tin = loads
    prev = prm.inner and prm.have_prev
    for i in members:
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
def _start_forces(members, Uf, fp, prm, mk, ps, cross, bd, loads):
    """The marker forces of a cluster before the passes: with warm start the previous step's,
    spread and applied as a first increment; else zero."""
    B = fp.xa.shape[1]
    z3 = (0.0, 0.0, 0.0)
    z6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if prm.warm:
        for i in members:
            spread_sphere(i, True, B, fp.Tbox[i], Uf, z6, z3, prm, mk, ps)
        for i in members:
            apply_loads(i, prm, ps, cross, mk.dFm, bd, loads)
    else:
        NL = mk.offs.shape[0]
        for i in members:
            for j in range(NL):
                m = i * NL + j
                mk.Fm[m, 0] = 0.0
                mk.Fm[m, 1] = 0.0
                mk.Fm[m, 2] = 0.0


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
def _solve_bodies(members, it, bd, ps):
    """The body responses of this pass for the agglomerates of a cluster (each solved once, at
    its first sphere; its matrix assembled on the first pass)."""
    for i in members:
        a = bd.sph_agg[i]
        if i == bd.first[a]:
            if it == 0:
                assemble_body(a, bd, ps.csum)
            solve_body(a, bd, ps.esum)


@jit.kernel
def _passes(members, Uf, sph, fp, prm, mk, ps, cross, bd, loads):
    """The ``n_iter`` passes of a cluster: interpolate the slip, solve the bodies' response
    (implicit coupling), spread the force increments, apply the load increments; then, with
    ``final_slip``, one more interpolation for the slip after the last pass."""
    B = fp.xa.shape[1]
    n_iter = prm.n_iter
    z3 = (0.0, 0.0, 0.0)
    z6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for it in range(n_iter + 1):
        want_slip = it == n_iter or (it == n_iter - 1 and not prm.final_slip)
        for i in members:
            interp_sphere(i, B, fp.Tbox[i], Uf, _target(i, prm, sph, bd), want_slip, it == 0, prm, mk, ps)
        if it == n_iter:
            break
        if prm.implicit:
            _solve_bodies(members, it, bd, ps)
        for i in members:
            if prm.implicit:
                a = bd.sph_agg[i]
                xs, arm = bd.xs, bd.arm
                spread_sphere(i, False, B, fp.Tbox[i], Uf, (xs[a, 0], xs[a, 1], xs[a, 2], xs[a, 3], xs[a, 4],
                              xs[a, 5]), (arm[i, 0], arm[i, 1], arm[i, 2]), prm, mk, ps)
            else:
                spread_sphere(i, False, B, fp.Tbox[i], Uf, z6, z3, prm, mk, ps)
        for i in members:
            apply_loads(i, prm, ps, cross, mk.dFm, bd, loads)
        if it == n_iter - 1 and not prm.final_slip:
            break


#: spheres per item of the work queue of the per-sphere setup of split clusters
SETUP_CHUNK = 4


@jit.parallel
def forcing(nwork, queue, split, sph, fp, nodes, prm, scratch, cross, mk, inn, bd, ps, loads):
    """The whole multi-direct forcing of one step, cluster by cluster (clusters share no stencil
    node, so each runs its setup and all its passes alone, on one thread, on data that stays in
    cache). ``nwork`` workers take the clusters in the order ``queue.order`` (largest first) from
    a shared queue (``queue.next[0]``, zero on entry), each as soon as it is free. The arguments
    are the NamedTuples of ``state.py``.

    ``split = (flag, spheres, next)``: clusters too large to share out (``flag[k] != 0``) have
    their per-sphere setup done first by all workers, ``SETUP_CHUNK`` spheres of ``spheres`` at a
    time from the shared counter ``next`` (zero on entry): that setup writes only the sphere's
    own entries, so the results are bitwise those of the cluster-by-cluster setup, whichever
    worker does it."""
    Uf = nodes.U.reshape(-1)
    order = queue.order
    flag, pre, pnext = split
    nchunk = (pre.size + SETUP_CHUNK - 1) // SETUP_CHUNK
    if nchunk > 0:
        for b in prange(nwork):
            box = scratch.box[numba.get_thread_id()]
            arow = scratch.rows[numba.get_thread_id()]
            for _ in range(nchunk):
                q = take_next(pnext)
                if q >= nchunk:
                    break
                for t in range(q * SETUP_CHUNK, min(pre.size, (q + 1) * SETUP_CHUNK)):
                    _setup_one(pre[t], sph, fp, nodes, prm, box, arow, cross, mk, inn)
    for b in prange(nwork):
        box = scratch.box[numba.get_thread_id()]
        arow = scratch.rows[numba.get_thread_id()]
        for _ in range(order.size):
            cq = take_next(queue.next)
            if cq >= order.size:
                break
            cl = order[cq]
            members = queue.members[queue.first[cl]:queue.first[cl + 1]]
            _setup_cluster(members, flag[cl] != 0, sph, fp, nodes, prm, box, arow, cross, mk, inn)
            _start_loads(members, prm, inn, bd, loads)
            _start_forces(members, Uf, fp, prm, mk, ps, cross, bd, loads)
            _passes(members, Uf, sph, fp, prm, mk, ps, cross, bd, loads)
