"""The immersed-boundary implementation before the x-run rewrite (solver/ibm.py as of commit
16d084d), kept verbatim as the reference that tests/test_ibm.py compares the fast one with.
"""
"""Immersed-boundary forcing of rigid spheres on the lattice: markers, delta kernel, multi-direct
forcing, implicit coupling to the rigid-body motion, and the hydrodynamic loads per sphere.

Markers
-------
Each primary sphere (input radius ``a_input``) carries ``N_L`` Lagrangian markers on a shell of
radius ``r_m = a_input - retraction``, placed with the golden-angle (Fibonacci) spiral, which
gives each point nearly the same share of the surface. The count follows Uhlmann's rule
``N_L = round(pi/3 (12 r_m^2 + 1))``, about one marker per lattice-cell area of the shell (409
markers at r_m = 5.7). Each marker stands for the volume
``dV = (4 pi / 3)((r_m + 1/2)^3 - (r_m - 1/2)^3) / N_L`` of a shell one lattice spacing thick,
which is 1 with Uhlmann's count (up to the rounding of ``N_L``). The markers keep their offsets
from the centre in the world frame (a sphere looks the same in every orientation); the spin enters
through the target velocity only. ``retraction`` (default 0.3, Breugem 2012) pulls the shell
inside the input surface, against the outward shift of the effective surface caused by the diffuse
kernel; the offset that remains is absorbed by the Ladd calibration (``solver/calibration.py``),
which maps a wanted hydrodynamic radius to ``a_input`` for given settings.

Delta kernel
------------
A marker at X interacts with the nodes of a tensor-product stencil with weight
``W = phi(x - X) phi(y - Y) phi(z - Z)``. ``roma3`` (default): the 3-point kernel of Roma, Peskin
& Berger (1999), support |r| < 3/2, 27 nodes. ``peskin4``: Peskin's 4-point kernel, support
|r| < 2, 64 nodes. Both satisfy, in 1-D and for any offset, sum phi = 1 and sum r phi = 0, so
interpolating a linear field is exact and spreading conserves force and torque. Node coordinates
follow docs/architecture.md (padded index p at p - 0.5). Along a periodic axis stencil indices are
wrapped into [1, n], so spheres crossing x = 0 or x = L act on both sides. Solid nodes (walls,
ridge) get no weight, and each marker's weights over its fluid nodes are renormalised to sum to
one: interpolation stays consistent and spreading stays exactly force-conserving next to a wall,
while the first moment (and so the torque transfer) is only approximate there.

Multi-direct forcing (Luo et al. 2007; Breugem 2012; Kempe & Froehlich 2012)
----------------------------------------------------------------------------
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

The node force goes into a dense (3, N) field in the fluid dtype that the caller passes to
``Fluid.step``; only stencil nodes are written and their list is kept, so ``clear`` resets just
those. Spreading is serial (a parallel scatter would race); interpolation runs in parallel.

Hydrodynamic loads and the inner fluid
--------------------------------------
Action = -reaction: markers of sphere i push the fluid with ``sum_m F_m dV``, so the marker part
of the load is ``F_ibm,i = -sum_m F_m dV`` and ``T_ibm,i = -sum_m (X_m - r_i) x F_m dV`` (about the
sphere centre). The IBM also pushes the fluid inside the shell, which is not part of the outer
flow. ``inner="lattice"`` (default; the approach of Kempe & Froehlich 2012 and Breugem 2012) takes
the momentum of that fluid from the lattice, ``P_i = sum_x alpha_i(x) m(x)`` and
``L_i = sum_x alpha_i(x) (x - r_i) x m(x)``, where ``alpha_i(x)`` is the fraction of the cell
around node x inside the sphere of radius ``a_input`` (level-set formula of Kempe & Froehlich over
the 8 cell corners) and ``m = j + F_total`` is the node momentum after this step's forcing and
collision. With dt = 1,

    F_h,i = F_ibm,i + (P_i^n - P_i^{n-1}),     T_h,i = T_ibm,i + (L_i^n - L_i^{n-1}).

Equivalently, the sphere feels the IBM force spread outside its surface plus the momentum that
reaches its inner cells through the lattice. Nothing assumes that the inner fluid moves rigidly
(the rigid alternative of Uhlmann 2005 goes unstable near rho_s / rho_f = 1.2). The moment-about-
a-moving-point term v_i x P_i is left out (it vanishes when the inner fluid moves with the
sphere). On the first call, or after ``reset``, the previous momenta are taken as this step's
momenta before forcing. ``inner="none"`` drops the correction (fixed spheres at steady state).

With a uniform body force on every node (the channel's pressure gradient) the IBM holds the inner
fluid against it, so the particle receives the pressure-gradient force g V_p, and a sphere held
fixed in a periodic box feels exactly rho g L^3 at steady state (Ladd's calibration).

Bookkeeping identity (tested): with ``j`` the pre-collision fluid momentum summed over all nodes,
``sum j^n + sum_a m_a v_a^n - sum_i P_i^{n-1}`` grows by exactly the applied forces each step.

Implicit coupling to the rigid-body motion
------------------------------------------
The IBM exchanges momentum with the fluid of a kernel shell about two lattice spacings thick
within one step. Its mass (and moment) is comparable to the sphere's own at a = 3-6 (the
spin-down time of a sphere at the seed's a = 6, rho_s = 2.5, nu = 1.61 is 3.7 steps), so driving
the markers with the sphere velocity of the start of the step and advancing the sphere with the
resulting load (explicit coupling) is unstable: a period-2 oscillation that grows, for the seed's
sphere without warm start, and with it at rho_s / rho = 1.5 (a = 6) or 2.5 (a = 3). :meth:`IBM.forces_for` therefore drives the markers to the velocity the agglomerate
will have at the end of the step, ``v_a + (F_h + F_other) / m_a`` and
``I_a^-1 (L_a + T_h + T_other)``, solved together with the forcing: every pass solves a 6x6 system
per agglomerate for the body's response to its own force increment (marker 'added mass'
``2 rho beta dV``, beta the share of the spread force landing outside the spheres), then moves the
end-of-step velocity by the exact load increment. The loads returned are the exact ones; advancing
the agglomerates with them (``rigid.Agglomerates.advance``) reproduces ``v_end`` and
``omega_end``. This is stable for density ratios down to 0.5 at a = 3 (tested at 1.5).
:meth:`IBM.forces` drives the markers with prescribed velocities (spheres held fixed or moved
kinematically).

Use, per time step::

    fl.prepare()
    F_o, T_o = agg.loads(F_other_spheres, T_other_spheres)  # contacts, lubrication, ...
    Fh, Th = ibm.forces_for(agg, F_o, T_o)                  # (nsph, 3) each
    F, T = agg.loads(Fh, Th)
    agg.advance(F + F_o, T + T_o, 1.0)
    fl.step(ibm.force)
    ibm.clear()
"""
import math

import numpy as np
from numba import njit, prange

KERNELS = ("roma3", "peskin4")
KERNEL_WIDTH = {"roma3": 3, "peskin4": 4}
INNER = ("lattice", "none")
N_ITER_DEFAULT = 3
RETRACTION_DEFAULT = 0.3
KERNEL_DEFAULT = "roma3"
HALF_DIAG = 0.5 * math.sqrt(3.0)  # half the diagonal of a lattice cell
_INNER_MODE = ["post"]


class IBMError(ValueError):
    """An immersed-boundary setting outside its allowed range."""


# ---------------------------------------------------------------------------------------------
# markers
# ---------------------------------------------------------------------------------------------
def marker_count(r):
    """Uhlmann's marker count for a shell of radius ``r`` (lattice units): pi/3 (12 r^2 + 1)."""
    return max(1, int(round(math.pi / 3.0 * (12.0 * r * r + 1.0))))


def fibonacci_sphere(n):
    """``n`` unit vectors spread evenly over the sphere (golden-angle spiral), shape (n, 3)."""
    k = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * k / n
    rho = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    return np.ascontiguousarray(np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1))


def marker_volume(r, n):
    """Volume per marker: a shell one lattice spacing thick around radius ``r``, over ``n``."""
    lo = max(r - 0.5, 0.0)
    return 4.0 * np.pi / 3.0 * ((r + 0.5) ** 3 - lo ** 3) / n


# ---------------------------------------------------------------------------------------------
# delta kernels
# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _phi(r, kid):
    """1-D kernel weight at distance ``r``: kid 0 = Roma 3-point, 1 = Peskin 4-point."""
    a = abs(r)
    if kid == 0:
        if a <= 0.5:
            return (1.0 + math.sqrt(1.0 - 3.0 * a * a)) / 3.0
        if a <= 1.5:
            b = 1.0 - a
            return (5.0 - 3.0 * a - math.sqrt(max(0.0, 1.0 - 3.0 * b * b))) / 6.0
        return 0.0
    if a <= 1.0:
        return (3.0 - 2.0 * a + math.sqrt(1.0 + 4.0 * a - 4.0 * a * a)) / 8.0
    if a <= 2.0:
        return (5.0 - 2.0 * a - math.sqrt(max(0.0, -7.0 + 12.0 * a - 4.0 * a * a))) / 8.0
    return 0.0


def delta_1d(r, kernel=KERNEL_DEFAULT):
    """The 1-D kernel phi(r) (numpy, elementwise) of ``kernel`` ('roma3' or 'peskin4')."""
    kid = _kernel_id(kernel)
    r = np.asarray(r, dtype=np.float64)
    return np.vectorize(lambda x: _phi(float(x), kid), otypes=[float])(r)


def _kernel_id(kernel):
    if kernel not in KERNELS:
        raise IBMError(f"ibm.kernel = {kernel!r} is outside the allowed set: {' | '.join(KERNELS)}")
    return KERNELS.index(kernel)


@njit(parallel=True, cache=True)
def _stencils(X, kid, S1, dims, periodic, solid, NY, NX, idx, w):
    """Stencil nodes (flat padded, -1 for none) and renormalised weights of markers ``X`` (M, 3).

    ``dims`` (nx, ny, nz), ``periodic`` (3,) int64, ``solid`` flat padded bool mask.
    """
    M = X.shape[0]
    CHUNK = 256
    for ch in prange((M + CHUNK - 1) // CHUNK):
        pidx = np.empty((3, 4), dtype=np.int64)
        pw = np.empty((3, 4))
        for m in range(ch * CHUNK, min(M, (ch + 1) * CHUNK)):
            for k in range(3):
                x = X[m, k]
                if S1 == 3:
                    base = int(math.floor(x))
                else:
                    base = int(math.floor(x + 0.5)) - 1
                n = dims[k]
                for s in range(S1):
                    p = base + s
                    pw[k, s] = _phi((p - 0.5) - x, kid)
                    if periodic[k] != 0:
                        p = (p - 1) % n + 1
                    elif p < 0 or p > n + 1:
                        p = -1
                    pidx[k, s] = p
            tot = 0.0
            c = 0
            for sz in range(S1):
                pz = pidx[2, sz]
                for sy in range(S1):
                    py = pidx[1, sy]
                    wzy = pw[2, sz] * pw[1, sy]
                    for sx in range(S1):
                        px = pidx[0, sx]
                        node = -1
                        wt = 0.0
                        if pz >= 0 and py >= 0 and px >= 0:
                            nd = (pz * NY + py) * NX + px
                            if not solid[nd]:
                                wt = wzy * pw[0, sx]
                                node = nd
                        if wt == 0.0:
                            node = -1
                        idx[m, c] = node
                        w[m, c] = wt
                        tot += wt
                        c += 1
            if tot > 0.0:
                inv = 1.0 / tot
                for s in range(c):
                    w[m, s] *= inv


def stencils(X, geometry, kernel=KERNEL_DEFAULT):
    """Stencil nodes and weights of points ``X`` (M, 3) on ``geometry``'s padded grid.

    Returns ``idx`` (M, S) int64 flat padded node indices (-1 where there is no node: solid or
    zero weight) and ``w`` (M, S) float64, renormalised to sum to one over each point's fluid
    nodes. S = 27 (roma3) or 64 (peskin4).
    """
    kid = _kernel_id(kernel)
    S1 = KERNEL_WIDTH[kernel]
    X = np.ascontiguousarray(np.asarray(X, dtype=np.float64).reshape(-1, 3))
    NZ, NY, NX = geometry.shape
    idx = np.empty((X.shape[0], S1 ** 3), dtype=np.int64)
    w = np.empty((X.shape[0], S1 ** 3))
    dims = np.array([geometry.nx, geometry.ny, geometry.nz], dtype=np.int64)
    per = np.array([1 if p else 0 for p in geometry.periodic], dtype=np.int64)
    _stencils(X, kid, S1, dims, per, np.ascontiguousarray(geometry.solid.ravel()), NY, NX, idx, w)
    return idx, w


@njit(cache=True)
def _interp_field(idx, w, field, out):
    """out (M, C) = sum_s w field[:, idx] for a flat field (C, N)."""
    for m in range(idx.shape[0]):
        for c in range(field.shape[0]):
            out[m, c] = 0.0
        for s in range(idx.shape[1]):
            n = idx[m, s]
            if n >= 0:
                for c in range(field.shape[0]):
                    out[m, c] += w[m, s] * field[c, n]


@njit(cache=True)
def _spread_field(idx, w, Fm, dV, field):
    """field (C, N) += sum_m w Fm dV (serial scatter)."""
    for m in range(idx.shape[0]):
        for s in range(idx.shape[1]):
            n = idx[m, s]
            if n >= 0:
                ww = w[m, s] * dV
                for c in range(field.shape[0]):
                    field[c, n] += ww * Fm[m, c]


def interpolate(idx, w, field):
    """Values (M, C) at the points of a stencil from a field (C, N) (flat padded nodes)."""
    field = np.ascontiguousarray(np.asarray(field, dtype=np.float64).reshape(np.shape(field)[0], -1))
    out = np.empty((idx.shape[0], field.shape[0]))
    _interp_field(idx, w, field, out)
    return out


def spread(idx, w, Fm, dV, N):
    """Spread point forces ``Fm`` (M, C) of volume ``dV`` to a new field (C, N)."""
    Fm = np.ascontiguousarray(np.asarray(Fm, dtype=np.float64))
    field = np.zeros((Fm.shape[1], N))
    _spread_field(idx, w, Fm, float(dV), field)
    return field


# ---------------------------------------------------------------------------------------------
# per-step kernels
# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _register(idx, slot, nodes, count, loc):
    """Map the stencil nodes to local slots (first seen, first numbered); returns the new count."""
    for m in range(idx.shape[0]):
        for s in range(idx.shape[1]):
            n = idx[m, s]
            if n < 0:
                loc[m, s] = -1
                continue
            k = slot[n]
            if k < 0:
                k = count
                slot[n] = k
                nodes[k] = n
                count += 1
            loc[m, s] = k
    return count


@njit(cache=True)
def _inner_cells(centres, R, dims, periodic, solid, NY, NX, slot, nodes, count,
                 e_loc, e_sph, e_alpha, e_off):
    """Lattice cells (partly) inside each sphere of radius R: local slot, sphere, volume
    fraction (level set over the 8 cell corners) and offset node - centre. Returns
    (number of entries, new node count)."""
    ne = 0
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    pp = np.empty(3, dtype=np.int64)
    for i in range(centres.shape[0]):
        for k in range(3):
            lo[k] = int(math.floor(centres[i, k] - R))
            hi[k] = int(math.floor(centres[i, k] + R)) + 1
        for pz in range(lo[2], hi[2] + 1):
            dz = pz - 0.5 - centres[i, 2]
            for py in range(lo[1], hi[1] + 1):
                dy = py - 0.5 - centres[i, 1]
                for px in range(lo[0], hi[0] + 1):
                    dx = px - 0.5 - centres[i, 0]
                    dc = math.sqrt(dx * dx + dy * dy + dz * dz)
                    if dc >= R + HALF_DIAG:  # all corners outside
                        continue
                    if dc <= R - HALF_DIAG:  # all corners inside
                        alpha = 1.0
                    else:
                        neg = 0.0
                        tot = 0.0
                        for cz in range(2):
                            zz = dz + cz - 0.5
                            for cy in range(2):
                                yy = dy + cy - 0.5
                                for cx in range(2):
                                    xx = dx + cx - 0.5
                                    ph = math.sqrt(xx * xx + yy * yy + zz * zz) - R
                                    tot += abs(ph)
                                    if ph < 0.0:
                                        neg -= ph
                        if neg == 0.0:
                            continue
                        alpha = neg / tot
                    ok = True
                    for k in range(3):
                        p = px if k == 0 else (py if k == 1 else pz)
                        n = dims[k]
                        if periodic[k] != 0:
                            p = (p - 1) % n + 1
                        elif p < 1 or p > n:
                            ok = False
                        pp[k] = p
                    if not ok:
                        continue
                    nd = (pp[2] * NY + pp[1]) * NX + pp[0]
                    if solid[nd]:
                        continue
                    kk = slot[nd]
                    if kk < 0:
                        kk = count
                        slot[nd] = kk
                        nodes[kk] = nd
                        count += 1
                    e_loc[ne] = kk
                    e_sph[ne] = i
                    e_alpha[ne] = alpha
                    e_off[ne, 0] = dx
                    e_off[ne, 1] = dy
                    e_off[ne, 2] = dz
                    ne += 1
    return ne, count


@njit(cache=True)
def _reset_slots(slot, nodes, count):
    for k in range(count):
        slot[nodes[k]] = -1


@njit(cache=True)
def _solve6(A, b, x):
    """x = A^-1 b for one 6x6 system (Gaussian elimination, partial pivoting; A, b overwritten)."""
    n = 6
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if p != c:
            for k in range(n):
                t = A[c, k]
                A[c, k] = A[p, k]
                A[p, k] = t
            t = b[c]
            b[c] = b[p]
            b[p] = t
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for k in range(c, n):
                A[r, k] -= f * A[c, k]
            b[r] -= f * b[c]
    for r in range(n - 1, -1, -1):
        t = b[r]
        for k in range(r + 1, n):
            t -= A[r, k] * x[k]
        x[r] = t / A[r, r]


@njit(cache=True)
def _apply(dFm, loc, w, dV, offs, e_loc, e_sph, e_alpha, e_off, ne, implicit, sph_agg, arm, mass,
           Iinv, va, wa, Fm, Floc, Fsph, Tsph, u, rho, dF, dFs, dTs):
    """Add the marker force increments dFm (M, 3): spread them, add the exact load increments
    per sphere (minus the marker forces, plus the inner cells' share of the spread force), move
    the agglomerates' end-of-step velocities (implicit coupling) and the node velocities."""
    M, S = loc.shape
    K = u.shape[0]
    NL = offs.shape[0]
    nsph = Fsph.shape[0]
    for m in range(M):
        for c in range(3):
            Fm[m, c] += dFm[m, c]
    for m in range(M):  # serial scatter (a parallel one would race)
        for s in range(S):
            k = loc[m, s]
            if k >= 0:
                ww = w[m, s] * dV
                dF[k, 0] += ww * dFm[m, 0]
                dF[k, 1] += ww * dFm[m, 1]
                dF[k, 2] += ww * dFm[m, 2]
    for i in range(nsph):
        for c in range(3):
            dFs[i, c] = 0.0
            dTs[i, c] = 0.0
    for m in range(M):
        i = m // NL
        j = m - i * NL
        ox = offs[j, 0]
        oy = offs[j, 1]
        oz = offs[j, 2]
        gx = dFm[m, 0] * dV
        gy = dFm[m, 1] * dV
        gz = dFm[m, 2] * dV
        dFs[i, 0] -= gx
        dFs[i, 1] -= gy
        dFs[i, 2] -= gz
        dTs[i, 0] -= oy * gz - oz * gy
        dTs[i, 1] -= oz * gx - ox * gz
        dTs[i, 2] -= ox * gy - oy * gx
    for q in range(ne):
        k = e_loc[q]
        i = e_sph[q]
        al = e_alpha[q]
        gx = al * dF[k, 0]
        gy = al * dF[k, 1]
        gz = al * dF[k, 2]
        ox = e_off[q, 0]
        oy = e_off[q, 1]
        oz = e_off[q, 2]
        dFs[i, 0] += gx
        dFs[i, 1] += gy
        dFs[i, 2] += gz
        dTs[i, 0] += oy * gz - oz * gy
        dTs[i, 1] += oz * gx - ox * gz
        dTs[i, 2] += ox * gy - oy * gx
    for i in range(nsph):
        for c in range(3):
            Fsph[i, c] += dFs[i, c]
            Tsph[i, c] += dTs[i, c]
    if implicit:
        for i in range(nsph):
            a = sph_agg[i]
            fx = dFs[i, 0]
            fy = dFs[i, 1]
            fz = dFs[i, 2]
            tx = dTs[i, 0] + arm[i, 1] * fz - arm[i, 2] * fy
            ty = dTs[i, 1] + arm[i, 2] * fx - arm[i, 0] * fz
            tz = dTs[i, 2] + arm[i, 0] * fy - arm[i, 1] * fx
            va[a, 0] += fx / mass[a]
            va[a, 1] += fy / mass[a]
            va[a, 2] += fz / mass[a]
            for c in range(3):
                wa[a, c] += Iinv[a, c, 0] * tx + Iinv[a, c, 1] * ty + Iinv[a, c, 2] * tz
    for k in range(K):
        h = 0.5 / rho[k]
        for c in range(3):
            u[k, c] += dF[k, c] * h
            Floc[k, c] += dF[k, c]
            dF[k, c] = 0.0


@njit(parallel=True, cache=True)
def _multi_direct(loc, w, u, rho, n_iter, dV, offs, alpha_node, e_loc, e_sph, e_alpha, e_off, ne,
                  implicit, sph_agg, arm, mass, Iw, Iinv, va, wa, vs, ws, Fm0, warm, final_slip,
                  Fm, Floc, Fsph, Tsph, slip):
    """Multi-direct forcing on the local node arrays u (K, 3), rho (K,).

    Accumulates the marker forces Fm (M, 3), the node forces Floc (K, 3) and the exact
    hydrodynamic loads per sphere Fsph, Tsph (nsph, 3; they arrive holding the explicit inner
    part). ``warm``: start from the marker forces ``Fm0`` of the previous step. Prescribed motion
    (``implicit`` False): targets from the sphere velocities vs, ws. Implicit coupling: the
    targets are the end-of-step velocities of the agglomerates va, wa (N, 3), which arrive as the
    prediction without this step's IBM loads and follow every exact load increment; each force
    increment comes from a 6x6 solve per agglomerate that includes the body's own response
    (marker 'added mass' 2 rho beta dV, beta the part of the spread force that lands outside the
    spheres). Writes the marker slip |U_d - U_m|: after the last pass when ``final_slip`` (one
    more interpolation), else as the last pass found it before correcting (an upper bound).
    """
    M, S = loc.shape
    K = u.shape[0]
    NL = offs.shape[0]
    nsph = Fsph.shape[0]
    NA = mass.shape[0]
    e = np.empty((M, 3))
    rm = np.empty(M)
    beta = np.empty(M)
    dFm = np.empty((M, 3))
    dF = np.zeros((K, 3))
    V = np.empty((nsph, 3))
    W = np.empty((nsph, 3))
    dFs = np.empty((nsph, 3))
    dTs = np.empty((nsph, 3))
    A = np.empty((NA, 6, 6))
    bb = np.empty((NA, 6))
    x = np.zeros((NA, 6))
    last = False
    for m in prange(M):
        b = 1.0
        if implicit:
            for s in range(S):
                k = loc[m, s]
                if k >= 0:
                    b -= w[m, s] * alpha_node[k]
        beta[m] = b
    if warm:
        _apply(Fm0, loc, w, dV, offs, e_loc, e_sph, e_alpha, e_off, ne, implicit, sph_agg, arm, mass,
               Iinv, va, wa, Fm, Floc, Fsph, Tsph, u, rho, dF, dFs, dTs)
    for it in range(n_iter + 1):
        for i in range(nsph):
            if implicit:
                a = sph_agg[i]
                W[i, 0] = wa[a, 0]
                W[i, 1] = wa[a, 1]
                W[i, 2] = wa[a, 2]
                V[i, 0] = va[a, 0] + wa[a, 1] * arm[i, 2] - wa[a, 2] * arm[i, 1]
                V[i, 1] = va[a, 1] + wa[a, 2] * arm[i, 0] - wa[a, 0] * arm[i, 2]
                V[i, 2] = va[a, 2] + wa[a, 0] * arm[i, 1] - wa[a, 1] * arm[i, 0]
            else:
                for c in range(3):
                    V[i, c] = vs[i, c]
                    W[i, c] = ws[i, c]
        for m in prange(M):
            i = m // NL
            j = m - i * NL
            ux = 0.0
            uy = 0.0
            uz = 0.0
            r = 0.0
            for s in range(S):
                k = loc[m, s]
                if k >= 0:
                    ww = w[m, s]
                    ux += ww * u[k, 0]
                    uy += ww * u[k, 1]
                    uz += ww * u[k, 2]
                    r += ww * rho[k]
            ox = offs[j, 0]
            oy = offs[j, 1]
            oz = offs[j, 2]
            e[m, 0] = V[i, 0] + W[i, 1] * oz - W[i, 2] * oy - ux
            e[m, 1] = V[i, 1] + W[i, 2] * ox - W[i, 0] * oz - uy
            e[m, 2] = V[i, 2] + W[i, 0] * oy - W[i, 1] * ox - uz
            rm[m] = r
            if it == n_iter or (it == n_iter - 1 and not final_slip):
                slip[m] = math.sqrt(e[m, 0] ** 2 + e[m, 1] ** 2 + e[m, 2] ** 2)
        if it == n_iter - 1 and not final_slip:
            last = True
        if it == n_iter:
            break
        if implicit:
            # A = [[m + C, -S], [S, I + sum c (|r|^2 1 - r r^T)]], S = sum c [r]x, C = sum c;
            # A x = -(sum c e, sum c r x e)
            for a in range(NA):
                for p in range(6):
                    bb[a, p] = 0.0
                    for q in range(6):
                        A[a, p, q] = 0.0
                for p in range(3):
                    A[a, p, p] = mass[a]
                    for q in range(3):
                        A[a, 3 + p, 3 + q] = Iw[a, p, q]
            for m in range(M):
                i = m // NL
                j = m - i * NL
                a = sph_agg[i]
                rx = arm[i, 0] + offs[j, 0]
                ry = arm[i, 1] + offs[j, 1]
                rz = arm[i, 2] + offs[j, 2]
                c = 2.0 * rm[m] * beta[m] * dV
                ex = e[m, 0]
                ey = e[m, 1]
                ez = e[m, 2]
                for p in range(3):
                    A[a, p, p] += c
                A[a, 0, 4] += c * rz
                A[a, 0, 5] -= c * ry
                A[a, 1, 3] -= c * rz
                A[a, 1, 5] += c * rx
                A[a, 2, 3] += c * ry
                A[a, 2, 4] -= c * rx
                A[a, 3, 1] -= c * rz
                A[a, 3, 2] += c * ry
                A[a, 4, 0] += c * rz
                A[a, 4, 2] -= c * rx
                A[a, 5, 0] -= c * ry
                A[a, 5, 1] += c * rx
                r2 = rx * rx + ry * ry + rz * rz
                A[a, 3, 3] += c * (r2 - rx * rx)
                A[a, 4, 4] += c * (r2 - ry * ry)
                A[a, 5, 5] += c * (r2 - rz * rz)
                A[a, 3, 4] -= c * rx * ry
                A[a, 4, 3] -= c * rx * ry
                A[a, 3, 5] -= c * rx * rz
                A[a, 5, 3] -= c * rx * rz
                A[a, 4, 5] -= c * ry * rz
                A[a, 5, 4] -= c * ry * rz
                bb[a, 0] -= c * ex
                bb[a, 1] -= c * ey
                bb[a, 2] -= c * ez
                bb[a, 3] -= c * (ry * ez - rz * ey)
                bb[a, 4] -= c * (rz * ex - rx * ez)
                bb[a, 5] -= c * (rx * ey - ry * ex)
            for a in range(NA):
                _solve6(A[a], bb[a], x[a])
        for m in prange(M):
            i = m // NL
            j = m - i * NL
            fx = e[m, 0]
            fy = e[m, 1]
            fz = e[m, 2]
            if implicit:
                a = sph_agg[i]
                rx = arm[i, 0] + offs[j, 0]
                ry = arm[i, 1] + offs[j, 1]
                rz = arm[i, 2] + offs[j, 2]
                fx += x[a, 0] + x[a, 4] * rz - x[a, 5] * ry
                fy += x[a, 1] + x[a, 5] * rx - x[a, 3] * rz
                fz += x[a, 2] + x[a, 3] * ry - x[a, 4] * rx
            dFm[m, 0] = 2.0 * rm[m] * fx
            dFm[m, 1] = 2.0 * rm[m] * fy
            dFm[m, 2] = 2.0 * rm[m] * fz
        _apply(dFm, loc, w, dV, offs, e_loc, e_sph, e_alpha, e_off, ne, implicit, sph_agg, arm, mass,
               Iinv, va, wa, Fm, Floc, Fsph, Tsph, u, rho, dF, dFs, dTs)
        if last:
            break


@njit(cache=True)
def _inner_momentum(e_loc, e_sph, e_alpha, e_off, ne, mom, P, Lm):
    """P_i = sum alpha m, L_i = sum alpha off x m over the inner cells of sphere i (m: node
    momentum (K, 3))."""
    for i in range(P.shape[0]):
        for c in range(3):
            P[i, c] = 0.0
            Lm[i, c] = 0.0
    for e in range(ne):
        k = e_loc[e]
        i = e_sph[e]
        a = e_alpha[e]
        mx = a * mom[k, 0]
        my = a * mom[k, 1]
        mz = a * mom[k, 2]
        ox, oy, oz = e_off[e, 0], e_off[e, 1], e_off[e, 2]
        P[i, 0] += mx
        P[i, 1] += my
        P[i, 2] += mz
        Lm[i, 0] += oy * mz - oz * my
        Lm[i, 1] += oz * mx - ox * mz
        Lm[i, 2] += ox * my - oy * mx


@njit(cache=True)
def _scatter_force(force, N, nodes, Floc, K):
    for k in range(K):
        n = nodes[k]
        for c in range(3):
            force[c * N + n] = Floc[k, c]


@njit(cache=True)
def _clear_force(force, N, nodes):
    for k in range(nodes.size):
        n = nodes[k]
        for c in range(3):
            force[c * N + n] = 0.0


# ---------------------------------------------------------------------------------------------
# orchestration
# ---------------------------------------------------------------------------------------------
_E1 = np.zeros(1)
_E2 = np.zeros((1, 3))
_E3 = np.zeros((1, 3, 3))
_EI = np.zeros(1, dtype=np.int64)


class IBM:
    """Direct-forcing immersed boundaries of equal spheres on a ``Fluid``.

    ``a_input``: input radius (lattice units; from ``calibration.input_radius`` for a wanted
    hydrodynamic radius), ``n_iter``: multi-direct forcing iterations (>= 1), ``kernel``:
    'roma3' | 'peskin4', ``retraction``: the marker shell sits at ``a_input - retraction``,
    ``inner``: 'lattice' | 'none', ``warm_start``: start each step's forcing from the previous
    step's marker forces (see the module docstring), ``measure_slip``: one more interpolation
    per step for the marker slip after the last pass (otherwise ``slip`` is the slip the last pass
    corrected, an upper bound). With no spheres nothing is computed and ``force`` is None.

    After :meth:`forces` / :meth:`forces_for`: ``force`` (the (3, N) field to pass to
    ``Fluid.step``, or None when no node is forced), the parts of the loads per sphere
    ``F_ibm``, ``T_ibm`` (markers) and ``F_inner``, ``T_inner`` (inner fluid), (nsph, 3), the
    inner-fluid momenta ``P_inner``, ``L_inner``, marker positions ``X`` (M, 3), marker forces per
    unit volume ``Fm`` (M, 3), the final marker slip ``slip`` (M,), and, after an implicit
    :meth:`forces_for`, the end-of-step velocities the markers were driven to, ``v_end`` and
    ``omega_end`` (N, 3), and the angular momentum ``L_end`` (N, 3) that goes with them
    (``omega_end`` uses this step's orientation; advancing gives ``L_end`` exactly).
    """

    def __init__(self, fluid, a_input, n_iter=N_ITER_DEFAULT, kernel=KERNEL_DEFAULT,
                 retraction=RETRACTION_DEFAULT, inner="lattice", warm_start=True, measure_slip=False):
        self.fluid = fluid
        self.measure_slip = bool(measure_slip)
        self._buf = {}
        self.warm_start = bool(warm_start)
        self._Fm_prev = None
        self.kid = _kernel_id(kernel)
        if not (a_input > 0 and math.isfinite(a_input)):
            raise IBMError(f"ibm.a_input = {a_input!r} is outside the allowed range (0, inf)")
        if int(n_iter) != n_iter or n_iter < 1:
            raise IBMError(f"ibm.n_iter = {n_iter!r} is outside the allowed range: integer >= 1")
        if not (0.0 <= retraction < a_input):
            raise IBMError(f"ibm.retraction = {retraction!r} is outside the allowed range [0, a_input)")
        if inner not in INNER:
            raise IBMError(f"ibm.inner = {inner!r} is outside the allowed set: {' | '.join(INNER)}")
        self.kernel = kernel
        self.S1 = KERNEL_WIDTH[kernel]
        self.a_input = float(a_input)
        self.n_iter = int(n_iter)
        self.retraction = float(retraction)
        self.inner = inner
        self.r_marker = self.a_input - self.retraction
        self.n_markers = marker_count(self.r_marker)
        self.dV = marker_volume(self.r_marker, self.n_markers)
        self.offsets = np.ascontiguousarray(self.r_marker * fibonacci_sphere(self.n_markers))
        geo = fluid.geometry
        self._dims = np.array([geo.nx, geo.ny, geo.nz], dtype=np.int64)
        self._per = np.array([1 if p else 0 for p in geo.periodic], dtype=np.int64)
        self._solid = np.ascontiguousarray(geo.solid.ravel())
        self._slot = None  # (N,) int64 node -> local slot, -1 when untouched (allocated on use)
        self._field = None  # dense (3, N) force field (allocated on use)
        self._touched = np.zeros(0, dtype=np.int64)
        self.P_inner = self.L_inner = None
        self.v_end = self.omega_end = None

    @property
    def settings(self):
        """The settings a calibration table must match."""
        return dict(kernel=self.kernel, n_iter=self.n_iter, retraction=self.retraction,
                    warm_start=self.warm_start)

    @property
    def force(self):
        """The (3, N) force field of the current step for ``Fluid.step``, or None if empty."""
        return self._field if self._touched.size else None

    def reset(self):
        """Forget the last step (inner-fluid momenta, warm-start marker forces): for a restart or a
        new scene."""
        self.P_inner = self.L_inner = None
        self._Fm_prev = None

    def get_state(self):
        """What the next step needs from this one (for checkpoints): a dict of arrays or None."""
        return dict(Fm_prev=self._Fm_prev, P_inner=self.P_inner, L_inner=self.L_inner)

    def set_state(self, state):
        """Restore :meth:`get_state` (a checkpoint)."""
        cp = lambda x: None if x is None else np.array(x, dtype=np.float64)
        self._Fm_prev = cp(state.get("Fm_prev"))
        self.P_inner = cp(state.get("P_inner"))
        self.L_inner = cp(state.get("L_inner"))

    def _buffer(self, name, shape, dtype=np.float64):
        """A work array kept between steps (contents undefined)."""
        b = self._buf.get(name)
        if b is None or b.shape != shape or b.dtype != dtype:
            b = self._buf[name] = np.empty(shape, dtype=dtype)
        return b

    def markers(self, centres):
        """Marker positions (nsph * N_L, 3) of spheres at ``centres`` (unwrapped)."""
        c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
        return (c[:, None, :] + self.offsets[None, :, :]).reshape(-1, 3)

    # -- the two entry points -------------------------------------------------------------------
    def forces(self, centres, velocities, omegas):
        """Prescribed motion: markers driven to ``v_i + omega_i x (X_m - r_i)``.

        ``centres``, ``velocities`` (of the centres), ``omegas``: (nsph, 3). For spheres held
        fixed or moved kinematically. Call between ``fluid.prepare()`` and
        ``fluid.step(ibm.force)``, once per step; then ``clear()``. Returns ``(F, T)``, (nsph, 3):
        hydrodynamic force and torque about the sphere centres, inner-fluid part included.
        """
        c = np.ascontiguousarray(np.asarray(centres, dtype=np.float64).reshape(-1, 3))
        n = c.shape[0]
        v = np.ascontiguousarray(np.asarray(velocities, dtype=np.float64).reshape(n, 3))
        w = np.ascontiguousarray(np.asarray(omegas, dtype=np.float64).reshape(n, 3))
        return self._compute(c, v, w, None)

    def forces_for(self, agg, F_other=None, T_other=None, implicit=True):
        """Free agglomerates (``rigid.Agglomerates``, ``update_spheres`` done): implicit coupling.

        The markers are driven to the velocities the agglomerates will have at the end of the
        step, ``v + (F_h + F_other)/m`` and ``I^-1 (L + T_h + T_other)`` (orientation of this
        step), solved together with the IBM forces, so that the stiff exchange of momentum
        between a sphere and the fluid in its kernel shell is stable. ``F_other``, ``T_other``
        (N, 3): the other loads on each agglomerate this step (about its centre of mass), or None;
        loads not given here are simply lagged. Returns the hydrodynamic loads per sphere
        ``(F, T)`` (nsph, 3); with ``agg.advance(*agg.loads(F, T) + others, 1.0)`` the
        agglomerates reach ``v_end``, ``omega_end``. ``implicit=False``: explicit coupling
        (markers follow the current velocities; unstable for light or small spheres).
        """
        if not implicit:
            return self.forces(agg.r, agg.vs, agg.omega[agg.agg])
        N = agg.n
        mass = np.ascontiguousarray(agg.m, dtype=np.float64)
        Iw = np.ascontiguousarray(agg.inertia_world())
        Iinv = np.ascontiguousarray(np.linalg.inv(Iw))
        va = np.array(agg.v, dtype=np.float64)
        Lp = np.array(agg.L, dtype=np.float64)
        if F_other is not None:
            va += np.asarray(F_other, dtype=np.float64).reshape(N, 3) / mass[:, None]
        if T_other is not None:
            Lp += np.asarray(T_other, dtype=np.float64).reshape(N, 3)
        wa = np.ascontiguousarray(np.einsum("aij,aj->ai", Iinv, Lp))
        rig = (np.ascontiguousarray(agg.agg, dtype=np.int64), np.ascontiguousarray(agg.arm), mass,
               Iw, Iinv, np.ascontiguousarray(va), wa)
        c = np.ascontiguousarray(agg.r, dtype=np.float64)
        return self._compute(c, np.zeros_like(c), np.zeros_like(c), rig)

    # -- the work ---------------------------------------------------------------------------------
    def _compute(self, c, v, w, rig):
        fl = self.fluid
        if self._touched.size:
            self.clear()
        nsph = c.shape[0]
        F = np.zeros((nsph, 3))
        T = np.zeros((nsph, 3))
        self.F_ibm, self.T_ibm, self.F_inner, self.T_inner = F.copy(), T.copy(), F.copy(), T.copy()
        if nsph == 0:
            self.X = np.zeros((0, 3))
            self.Fm = np.zeros((0, 3))
            self.slip = np.zeros(0)
            self.P_inner = self.L_inner = None
            self._Fm_prev = None
            if rig is not None:
                self.v_end, self.omega_end = rig[5], rig[6]
            return F, T
        fl.prepare()
        N = fl.N
        NZ, NY, NX = fl.shape
        if self._slot is None:
            self._slot = np.full(N, -1, dtype=np.int64)
            self._field = np.zeros((3, N), dtype=fl.dtype)
        X = self.markers(c)
        M = X.shape[0]
        S = self.S1 ** 3
        idx = self._buffer("idx", (M, S), np.int64)
        wts = self._buffer("w", (M, S))
        _stencils(X, self.kid, self.S1, self._dims, self._per, self._solid, NY, NX, idx, wts)
        # local node numbering: stencil nodes first, then the inner cells
        lattice_inner = self.inner == "lattice"
        cap_e = nsph * (int(math.floor(2.0 * self.a_input)) + 3) ** 3 if lattice_inner else 0
        nodes = self._buffer("nodes", (M * S + cap_e,), np.int64)
        loc = self._buffer("loc", (M, S), np.int32)
        K = _register(idx, self._slot, nodes, 0, loc)
        Kf = K  # the nodes that carry force
        ce = max(cap_e, 1)
        e_loc = self._buffer("e_loc", (ce,), np.int64)
        e_sph = self._buffer("e_sph", (ce,), np.int64)
        e_alpha = self._buffer("e_alpha", (ce,))
        e_off = self._buffer("e_off", (ce, 3))
        ne = 0
        if lattice_inner:
            ne, K = _inner_cells(c, self.a_input, self._dims, self._per, self._solid, NY, NX,
                                 self._slot, nodes, K, e_loc, e_sph, e_alpha, e_off)
        _reset_slots(self._slot, nodes, K)
        nodes = nodes[:K]
        rho, j = fl.moments_at(nodes)
        g = fl.body_force
        u = np.ascontiguousarray(((j + 0.5 * g[:, None]) / rho).T)  # (K, 3)
        alpha_node = np.bincount(e_loc[:ne], weights=e_alpha[:ne], minlength=K) if ne else np.zeros(K)
        # explicit part of the inner-fluid correction: momentum before this step's IBM force
        if lattice_inner:
            mom0 = np.ascontiguousarray((j + g[:, None]).T)
            P0 = np.empty((nsph, 3))
            L0 = np.empty((nsph, 3))
            _inner_momentum(e_loc, e_sph, e_alpha, e_off, ne, mom0, P0, L0)
            if self.P_inner is None or self.P_inner.shape != P0.shape:
                Pp, Lp = P0, L0
            else:
                Pp, Lp = self.P_inner, self.L_inner
            F += P0 - Pp
            T += L0 - Lp
        implicit = rig is not None
        if implicit:
            sph_agg, arm, mass, Iw, Iinv, va, wa = rig
            Fa = np.zeros((mass.size, 3))
            Ta = np.zeros((mass.size, 3))
            np.add.at(Fa, sph_agg, F)
            np.add.at(Ta, sph_agg, T + np.cross(arm, F))
            va += Fa / mass[:, None]
            wa += np.einsum("aij,aj->ai", Iinv, Ta)
        else:
            sph_agg, arm, mass, Iw, Iinv, va, wa = _EI, _E2, _E1, _E3, _E3, _E2, _E2
        Fm = np.zeros((M, 3))
        Floc = np.zeros((K, 3))
        slip = np.empty(M)
        warm = self.warm_start and self._Fm_prev is not None and self._Fm_prev.shape == Fm.shape
        Fm0 = self._Fm_prev if warm else Fm
        _multi_direct(loc, wts, u, rho, self.n_iter, self.dV, self.offsets, alpha_node,
                      e_loc, e_sph, e_alpha, e_off, ne, implicit, sph_agg, arm, mass, Iw, Iinv,
                      va, wa, v, w, Fm0, warm, self.measure_slip, Fm, Floc, F, T, slip)
        if self.warm_start:
            self._Fm_prev = Fm.copy()
        self._touched = nodes[:Kf].copy()
        _scatter_force(self._field.reshape(-1), N, self._touched, Floc, Kf)
        # diagnostics and the inner momenta after forcing (for the next step)
        NL = self.n_markers
        Fm3 = Fm.reshape(nsph, NL, 3)
        self.F_ibm = -self.dV * Fm3.sum(axis=1)
        self.T_ibm = -self.dV * np.cross(self.offsets[None], Fm3).sum(axis=1)
        self.F_inner = F - self.F_ibm
        self.T_inner = T - self.T_ibm
        if lattice_inner:
            mom1 = np.ascontiguousarray((j + g[:, None]).T + Floc)
            P1 = np.empty((nsph, 3))
            L1 = np.empty((nsph, 3))
            _inner_momentum(e_loc, e_sph, e_alpha, e_off, ne, mom1, P1, L1)
            self.P_inner, self.L_inner = P1, L1
            self.inner_volume = np.bincount(e_sph[:ne], weights=e_alpha[:ne], minlength=nsph)
        self.X, self.Fm, self.slip = X, Fm, slip
        if implicit:
            self.v_end, self.omega_end = va, wa
            self.L_end = np.einsum("aij,aj->ai", Iw, wa)
        return F, T

    def clear(self):
        """Zero the force field at the nodes forced in the last call (call after the step)."""
        if self._touched.size:
            _clear_force(self._field.reshape(-1), self.fluid.N, self._touched)
            self._touched = np.zeros(0, dtype=np.int64)
