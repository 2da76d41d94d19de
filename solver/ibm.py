"""Immersed-boundary forcing of rigid spheres on the lattice: markers, delta kernel, multi-direct
forcing, and the hydrodynamic loads per primary sphere.

Markers
-------
Each primary sphere (input radius ``a_input``) carries ``N_L`` Lagrangian markers on a shell of
radius ``r_m = a_input - retraction``, placed with the golden-angle (Fibonacci) spiral, which
spreads them with near-uniform area per point. The count follows Uhlmann's rule
``N_L = round(pi/3 (12 r_m^2 + 1))``, i.e. about one marker per lattice-cell area of the shell.
Each marker stands for the volume ``dV = (4 pi / 3)((r_m + 1/2)^3 - (r_m - 1/2)^3) / N_L`` of a
shell one lattice spacing thick; with Uhlmann's count that is ``dV = 1`` (up to the rounding of
``N_L``). Markers are fixed in the world frame relative to the sphere centre (a sphere looks the
same in every orientation), so the sphere's spin enters only through the target velocity.
``retraction`` (default 0.3, Breugem 2012) pulls the shell inside the input surface to offset the
outward shift of the effective surface that the diffuse kernel causes; whatever offset is left is
absorbed by the Ladd calibration (``solver/calibration.py``), which maps the wanted hydrodynamic
radius to ``a_input`` for given settings.

Delta kernel
------------
A marker at position X interacts with the nodes x of a tensor-product stencil with weight
``W = phi(x - X) phi(y - Y) phi(z - Z)``. ``roma3`` (default): the 3-point kernel of Roma, Peskin
& Berger (1999), support |r| < 3/2, 27 nodes. ``peskin4``: Peskin's 4-point cosine-free kernel,
support |r| < 2, 64 nodes. Both give, in 1-D and for any offset, sum phi = 1 and
sum r phi = 0, so interpolation of a linear field is exact and spreading conserves force and
torque. Node coordinates follow docs/architecture.md: padded index p sits at p - 0.5. Along a
periodic axis stencil indices are wrapped into [1, n] (spheres crossing x = 0 or x = L act on both
sides). Along a walled axis, and at the ridge, solid nodes get no weight: each marker's weights
over its fluid nodes are renormalised to sum to one, which keeps interpolation consistent and
spreading exactly force-conserving next to a wall (the first moment is then only approximate
there, so the torque transfer near a wall is approximate as well).

Multi-direct forcing (Luo et al. 2007; Breugem 2012; Kempe & Froehlich 2012)
----------------------------------------------------------------------------
Before a fluid step, with the pre-collision density and momentum ``rho, j`` of the stencil nodes:

1. ``u = (j + g/2) / rho`` (the Guo velocity with only the uniform body force g).
2. ``n_iter`` times: interpolate ``U_m = sum W u`` and ``rho_m = sum W rho`` at the markers,
   ``dF_m = 2 rho_m (U_d - U_m)`` (force per unit volume), spread ``dF(x) = sum_m W dF_m dV``,
   accumulate it in the node force ``F(x)`` and update ``u(x) += dF(x) / (2 rho(x))``.

The factor 2: with Guo forcing a node force F shifts the velocity of this step by F/(2 rho), so
2 rho (U_d - U) is the force that moves an isolated node velocity exactly onto U_d. The diffuse
kernel spreads it over neighbouring nodes, so one pass removes only part of the slip (about half
for a shell of markers one lattice spacing apart); the iterations remove the rest geometrically.
The target velocity of marker m of sphere i is ``U_d = v_i + omega_a x (X_m - r_i)``, with
``v_i = v_a + omega_a x (r_i - r_a)`` the velocity of the sphere centre (``rigid.Agglomerates.vs``).

The node force ``F`` goes into a dense (3, N) field of the fluid dtype that the caller passes to
``Fluid.step``; only stencil nodes are written and the list of them is kept, so ``clear`` resets
just those. Spreading is serial (a parallel scatter would race); interpolation runs in parallel.

Hydrodynamic loads
------------------
Action = -reaction: the force of the markers of sphere i on the fluid is ``sum_m dF_m dV`` (the
total of the node forces they spread), so the fluid pushes the sphere with
``F_ibm,i = -sum_m F_m dV`` and ``T_ibm,i = -sum_m (X_m - r_i) x F_m dV`` (torque about the sphere
centre). The IBM also forces the fluid *inside* the shell; the physical load on the particle is the
IBM load plus the rate of change of the momentum of that inner fluid. ``inner="lattice"``
(default, the approach of Kempe & Froehlich 2012 and Breugem 2012) takes that momentum from the
lattice: ``P_i = sum_x alpha_i(x) rho u(x)`` and ``L_i = sum_x alpha_i(x) (x - r_i) x rho u(x)``,
with ``alpha_i`` the fraction of the lattice cell around node x inside the sphere of radius
``a_input`` (Kempe & Froehlich's level-set formula from the 8 cell corners), and ``rho u`` the
momentum of this step after forcing, ``j + F_total / 2``. Then, per step (dt = 1),

    F_h,i = F_ibm,i + (P_i^n - P_i^{n-1}),
    T_h,i = T_ibm,i + (L_i^n - L_i^{n-1}) + v_i x P_i^n.

(The last term is the moment about a moving point; it vanishes for rigid inner motion.) It is
explicit in the particle motion and needs no assumption that the inner fluid moves rigidly, which
is what keeps density ratios down to about 1.5 (and below) stable; the rigid-inner-fluid
alternative (Uhlmann 2005), ``rho_f V_p dv/dt``, becomes unstable near rho_s / rho_f = 1.2.
On the first call (or after ``reset_inner``) the previous momenta are taken equal to the current
ones. ``inner="none"`` drops the correction (fixed particles at steady state need none).

With a uniform body force on every node (the channel's pressure gradient), the IBM holds the inner
fluid against it, so the particle receives the pressure-gradient force g V_p automatically, and a
sphere held fixed in a periodic box feels exactly rho g L^3 at steady state (Ladd's calibration).

Bookkeeping identity (tested): with ``j`` the pre-collision fluid momentum summed over all nodes,
``sum j^n + sum_a m_a v_a^n - sum_i P_i^{n-1}`` grows by exactly the applied forces each step.

Use, per time step::

    fl.prepare()
    Fh, Th = ibm.forces(agg.r, agg.vs, agg.omega[agg.agg])   # (nsph, 3) each
    F, T = agg.loads(Fh + other, Th)                         # about the centres of mass
    agg.advance(F, T, 1.0)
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
    for m in prange(M):
        pidx = np.empty((3, 4), dtype=np.int64)
        pw = np.empty((3, 4))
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
                for sx in range(S1):
                    px = pidx[0, sx]
                    node = -1
                    wt = 0.0
                    if pz >= 0 and py >= 0 and px >= 0:
                        nd = (pz * NY + py) * NX + px
                        if not solid[nd]:
                            wt = pw[2, sz] * pw[1, sy] * pw[0, sx]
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


@njit(parallel=True, cache=True)
def _multi_direct(loc, w, u, rho, Ud, n_iter, dV, Fm, Floc, dF, dFm, slip):
    """Multi-direct forcing on local node arrays: u (3, K), rho (K,); accumulates the marker
    forces Fm (M, 3) and node forces Floc (3, K). Writes the final marker slip |U_d - U_m|."""
    M, S = loc.shape
    K = u.shape[1]
    for it in range(n_iter + 1):
        for m in prange(M):
            ux = 0.0
            uy = 0.0
            uz = 0.0
            r = 0.0
            for s in range(S):
                k = loc[m, s]
                if k >= 0:
                    ww = w[m, s]
                    ux += ww * u[0, k]
                    uy += ww * u[1, k]
                    uz += ww * u[2, k]
                    r += ww * rho[k]
            ex = Ud[m, 0] - ux
            ey = Ud[m, 1] - uy
            ez = Ud[m, 2] - uz
            if it == n_iter:
                slip[m] = math.sqrt(ex * ex + ey * ey + ez * ez)
            else:
                dFm[m, 0] = 2.0 * r * ex
                dFm[m, 1] = 2.0 * r * ey
                dFm[m, 2] = 2.0 * r * ez
                Fm[m, 0] += dFm[m, 0]
                Fm[m, 1] += dFm[m, 1]
                Fm[m, 2] += dFm[m, 2]
        if it == n_iter:
            break
        for m in range(M):  # serial scatter
            for s in range(S):
                k = loc[m, s]
                if k >= 0:
                    ww = w[m, s] * dV
                    dF[0, k] += ww * dFm[m, 0]
                    dF[1, k] += ww * dFm[m, 1]
                    dF[2, k] += ww * dFm[m, 2]
        for k in prange(K):
            h = 0.5 / rho[k]
            for c in range(3):
                u[c, k] += dF[c, k] * h
                Floc[c, k] += dF[c, k]
                dF[c, k] = 0.0


@njit(cache=True)
def _sphere_loads(Fm, offs, nsph, dV, F, T):
    """F_i = -sum_m Fm dV, T_i = -sum_m off x Fm dV over the NL markers of each sphere."""
    NL = offs.shape[0]
    for i in range(nsph):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        for j in range(NL):
            m = i * NL + j
            ax, ay, az = offs[j, 0], offs[j, 1], offs[j, 2]
            gx, gy, gz = Fm[m, 0], Fm[m, 1], Fm[m, 2]
            fx += gx
            fy += gy
            fz += gz
            tx += ay * gz - az * gy
            ty += az * gx - ax * gz
            tz += ax * gy - ay * gx
        F[i, 0] = -fx * dV
        F[i, 1] = -fy * dV
        F[i, 2] = -fz * dV
        T[i, 0] = -tx * dV
        T[i, 1] = -ty * dV
        T[i, 2] = -tz * dV


@njit(cache=True)
def _inner_momentum(e_loc, e_sph, e_alpha, e_off, ne, mom, P, Lm):
    """P_i = sum alpha (rho u), L_i = sum alpha off x (rho u) over the inner cells of sphere i."""
    for i in range(P.shape[0]):
        for c in range(3):
            P[i, c] = 0.0
            Lm[i, c] = 0.0
    for e in range(ne):
        k = e_loc[e]
        i = e_sph[e]
        a = e_alpha[e]
        mx = a * mom[0, k]
        my = a * mom[1, k]
        mz = a * mom[2, k]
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
            force[c * N + n] = Floc[c, k]


@njit(cache=True)
def _clear_force(force, N, nodes):
    for k in range(nodes.size):
        n = nodes[k]
        for c in range(3):
            force[c * N + n] = 0.0


# ---------------------------------------------------------------------------------------------
# orchestration
# ---------------------------------------------------------------------------------------------
class IBM:
    """Direct-forcing immersed boundaries of equal spheres on a ``Fluid``.

    ``a_input``: input radius (lattice units; from ``calibration.input_radius`` for a wanted
    hydrodynamic radius), ``n_iter``: multi-direct forcing iterations (>= 1), ``kernel``:
    'roma3' | 'peskin4', ``retraction``: shell radius ``a_input - retraction``, ``inner``:
    'lattice' | 'none' (see the module docstring).

    After :meth:`forces`: ``force`` (the (3, N) field to pass to ``Fluid.step``, or None when no
    node is forced), per-sphere parts ``F_ibm``, ``T_ibm``, ``F_inner``, ``T_inner`` (nsph, 3),
    inner-fluid momenta ``P_inner``, ``L_inner`` and their previous values ``P_inner_prev``,
    ``L_inner_prev``, marker positions ``X`` (M, 3), marker forces per unit volume ``Fm`` (M, 3)
    and the final marker slip ``slip`` (M,).
    """

    def __init__(self, fluid, a_input, n_iter=N_ITER_DEFAULT, kernel=KERNEL_DEFAULT,
                 retraction=RETRACTION_DEFAULT, inner="lattice"):
        self.fluid = fluid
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
        self.P_inner_prev = None
        self.L_inner_prev = None
        self.P_inner = self.L_inner = None

    @property
    def settings(self):
        """The settings a calibration table must match."""
        return dict(kernel=self.kernel, n_iter=self.n_iter, retraction=self.retraction)

    @property
    def force(self):
        """The (3, N) force field of the current step for ``Fluid.step``, or None if empty."""
        return self._field if self._touched.size else None

    def reset_inner(self):
        """Forget the previous inner-fluid momenta (next call applies no inner correction)."""
        self.P_inner_prev = self.L_inner_prev = None

    def markers(self, centres):
        """Marker positions (nsph * N_L, 3) of spheres at ``centres`` (unwrapped)."""
        c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
        return (c[:, None, :] + self.offsets[None, :, :]).reshape(-1, 3)

    def forces(self, centres, velocities, omegas):
        """Compute this step's IBM force field and the hydrodynamic loads per sphere.

        ``centres``, ``velocities`` (of the centres), ``omegas`` (of the owning agglomerate):
        (nsph, 3). Call between ``fluid.prepare()`` and ``fluid.step(ibm.force)``; then
        ``clear()``. Returns ``(F, T)``, (nsph, 3): hydrodynamic force and torque about the
        sphere centres, inner-fluid correction included.
        """
        fl = self.fluid
        if self._touched.size:
            self.clear()
        c = np.ascontiguousarray(np.asarray(centres, dtype=np.float64).reshape(-1, 3))
        nsph = c.shape[0]
        F = np.zeros((nsph, 3))
        T = np.zeros((nsph, 3))
        self.F_ibm, self.T_ibm = F.copy(), T.copy()
        self.F_inner, self.T_inner = F.copy(), T.copy()
        if nsph == 0:
            self.X = np.zeros((0, 3))
            self.Fm = np.zeros((0, 3))
            self.slip = np.zeros(0)
            return F, T
        v = np.asarray(velocities, dtype=np.float64).reshape(nsph, 3)
        w = np.asarray(omegas, dtype=np.float64).reshape(nsph, 3)
        fl.prepare()
        N = fl.N
        NZ, NY, NX = fl.shape
        if self._slot is None:
            self._slot = np.full(N, -1, dtype=np.int64)
            self._field = np.zeros((3, N), dtype=fl.dtype)
        # markers, target velocities, stencils
        X = self.markers(c)
        NL = self.n_markers
        offs = np.broadcast_to(self.offsets[None], (nsph, NL, 3))
        Ud = (v[:, None, :] + np.cross(w[:, None, :], offs)).reshape(-1, 3)
        Ud = np.ascontiguousarray(Ud)
        M = X.shape[0]
        S = self.S1 ** 3
        idx = np.empty((M, S), dtype=np.int64)
        wts = np.empty((M, S))
        _stencils(X, self.kid, self.S1, self._dims, self._per, self._solid, NY, NX, idx, wts)
        # local node numbering: stencil nodes first, then the inner cells
        if self.inner == "lattice":
            box = int(math.floor(2.0 * self.a_input)) + 3
            cap_e = nsph * box ** 3
        else:
            cap_e = 0
        nodes = np.empty(M * S + cap_e, dtype=np.int64)
        loc = np.empty((M, S), dtype=np.int64)
        K = _register(idx, self._slot, nodes, 0, loc)
        Kf = K  # nodes that can carry force
        if self.inner == "lattice":
            e_loc = np.empty(cap_e, dtype=np.int64)
            e_sph = np.empty(cap_e, dtype=np.int64)
            e_alpha = np.empty(cap_e)
            e_off = np.empty((cap_e, 3))
            ne, K = _inner_cells(c, self.a_input, self._dims, self._per, self._solid, NY, NX,
                                 self._slot, nodes, K, e_loc, e_sph, e_alpha, e_off)
        _reset_slots(self._slot, nodes, K)
        nodes = nodes[:K]
        rho, j = fl.moments_at(nodes)
        g = fl.body_force
        u = np.ascontiguousarray((j + 0.5 * g[:, None]) / rho)
        Fm = np.zeros((M, 3))
        Floc = np.zeros((3, K))
        dF = np.zeros((3, K))
        dFm = np.empty((M, 3))
        slip = np.empty(M)
        _multi_direct(loc, wts, u, rho, Ud, self.n_iter, self.dV, Fm, Floc, dF, dFm, slip)
        _sphere_loads(Fm, self.offsets, nsph, self.dV, self.F_ibm, self.T_ibm)
        self._touched = np.ascontiguousarray(nodes[:Kf])
        _scatter_force(self._field.reshape(-1), N, self._touched, Floc, Kf)
        self.X, self.Fm, self.slip = X, Fm, slip
        self.idx, self.w = idx, wts
        F += self.F_ibm
        T += self.T_ibm
        if self.inner == "lattice":
            mom = rho * u  # j + (g + F_ibm)/2 after forcing
            P = np.empty((nsph, 3))
            Lm = np.empty((nsph, 3))
            _inner_momentum(e_loc, e_sph, e_alpha, e_off, ne, mom, P, Lm)
            if self.P_inner_prev is None or self.P_inner_prev.shape != P.shape:
                self.P_inner_prev, self.L_inner_prev = P.copy(), Lm.copy()
            elif self.P_inner is not None and self.P_inner.shape == P.shape:
                self.P_inner_prev, self.L_inner_prev = self.P_inner, self.L_inner
            self.P_inner, self.L_inner = P, Lm
            self.F_inner = P - self.P_inner_prev
            self.T_inner = Lm - self.L_inner_prev + np.cross(v, P)
            self.inner_volume = np.bincount(e_sph[:ne], weights=e_alpha[:ne], minlength=nsph)
            F += self.F_inner
            T += self.T_inner
        return F, T

    def forces_for(self, agg):
        """:meth:`forces` for a ``rigid.Agglomerates`` state (its ``update_spheres`` done)."""
        return self.forces(agg.r, agg.vs, agg.omega[agg.agg])

    def clear(self):
        """Zero the force field at the nodes forced in the last :meth:`forces` call."""
        if self._touched.size:
            _clear_force(self._field.reshape(-1), self.fluid.N, self._touched)
            self._touched = np.zeros(0, dtype=np.int64)
