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
``Fluid.step``; only the nodes of the spheres' footprints are written (as x-runs), so ``clear``
resets just those, and ``Fluid.step(force, ibm.forced_runs)`` reads just those.

How a step is computed (docs/performance-coupling.md has the measurements)
---------------------------------------------------------------------------
The arithmetic is that of the description above (tests/test_ibm.py checks it to round-off
against golden outputs of the implementation it replaced, solver/ibm.py of commit 16d084d, in
tests/data/ibm_golden.npz); the work is laid out for the cache:

* Footprints and x-runs. Every sphere owns a box of B^3 padded nodes holding its footprint: the
  stencil nodes of its markers and its inner cells, per (z, y) row an x-interval. The intervals
  of all spheres are merged row by row into x-runs of distinct nodes; the runs number the local
  "slots". ``Fluid.moments_on_runs`` reads rho and j on the runs, each run as 19 contiguous rows
  of the population array (layout f[z][y][q][x]), once per step. A per-sphere table maps box
  nodes to slots; per slot the velocity and 1/(2 rho) sit together (U = (ux, uy, uz, h)), solid
  nodes and nodes outside the fluid hold zeros, so they take no weight and get no force.
* Stencils are separable: per marker three 1-D weight triples (Roma: one square root per axis,
  from the kernel's moment conditions), computed once per step with the normalisation over fluid
  nodes folded in, and reused by every pass. Interpolation and spreading work on the 4-wide
  (x, y, z, h) slots with explicit vector instructions.
* Clusters. Spheres closer than 2 (r_m + hw sqrt 3) may share stencil nodes; the connected
  groups of such spheres (and of the spheres of one agglomerate) share none with the others. The
  multi-direct passes of a cluster only read and write its own nodes, so each cluster runs its
  whole step (per-sphere setup, warm start, all passes, the per-agglomerate 6x6 solves) alone,
  on one thread, on data that stays in cache; the slots are numbered cluster by cluster. Threads
  take the clusters, largest first, from a shared work queue (an atomic counter), each as soon as
  it is free. Results do not depend on the thread count or on which thread takes which cluster
  (tested).
  Spreading needs no atomics: no two threads touch the same node (but the dummy slot of the
  nodes outside the fluid, which only ever receives zeros).
* Inner cells: per sphere the volume fractions (level set over the cell corners, evaluated on
  the corner grid of the box) give the inner momentum before forcing; the inner cells' share of
  a spread marker force is linear in the force, so per marker ``gam = sum w alpha`` and its
  first moment are computed once per step (for the marker's own sphere and, as "cross entries",
  for the touching neighbours whose cells its stencil reaches). The loads of each pass and the
  inner momentum after forcing follow from the marker forces alone, and the node force is
  ``F = 2 rho (u - u0)`` from the final slot velocities.
* Small problems (fewer than ``IBM.SERIAL_MARKERS`` markers) run on one thread.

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
    fl.step(ibm.force, ibm.forced_runs)                     # force read on the forced runs only
    ibm.clear()
"""
import math
import time

import numba
import numpy as np
from llvmlite import ir
from numba import prange, types
from numba.core import cgutils
from numba.extending import intrinsic
from .. import jit
from ..particles.neighbours import find_root, pair_list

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
@jit.kernel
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


@jit.parallel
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


@jit.kernel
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


@jit.kernel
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
#
# Work layout. Every sphere owns a box of B^3 padded nodes (origin ``o``, (nsph, 3)) that holds
# its footprint: the stencil nodes of its markers and its inner cells. The footprints of all
# spheres, row by row, are merged into x-runs of distinct nodes; the runs number the local
# "slots" 0..K-1 (slot K is a dummy that stands for nodes outside the fluid interior).
# ``Tbox`` (nsph, B^3) int32 maps a node of a sphere's box to its slot. Per slot: ``G`` =
# (jx, jy, jz, rho) from the lattice, ``U`` = (ux, uy, uz, h) with h = 1/(2 rho); solid nodes
# and the dummy hold zeros (so they carry no weight and receive no force). Stencil weights are
# recomputed from the marker position when needed (three 1-D weights per axis).
# ---------------------------------------------------------------------------------------------
# 4-wide float64 vector operations on (x, y, z, h)-quadruplets of flat arrays (explicit LLVM
# vector code: numba's loop vectoriser does not touch these short, indirect loops)
_V4 = ir.VectorType(ir.DoubleType(), 4)
_I32 = ir.IntType(32)
_T4 = types.UniTuple(types.float64, 4)


def _vptr(context, builder, aryty, ary_v, idx_v):
    ary = context.make_array(aryty)(context, builder, ary_v)
    ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [idx_v], wraparound=False)
    return builder.bitcast(ptr, _V4.as_pointer())


def _splat(builder, x):
    v = builder.insert_element(ir.Constant(_V4, ir.Undefined), x, ir.Constant(_I32, 0))
    return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(_I32, 4), [0, 0, 0, 0]))


def _to_vec(builder, tup):
    v = ir.Constant(_V4, ir.Undefined)
    for k in range(4):
        v = builder.insert_element(v, builder.extract_value(tup, k), ir.Constant(_I32, k))
    return v


def _to_tuple(context, builder, v):
    out = cgutils.get_null_value(context.get_value_type(_T4))
    for k in range(4):
        out = builder.insert_value(out, builder.extract_element(v, ir.Constant(_I32, k)), k)
    return out


def _fma(builder, a, b, c):
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_V4, [_V4, _V4, _V4]), "llvm.fma.v4f64")
    return builder.call(fn, [a, b, c])


@intrinsic
def _vfma(typingctx, acc, w, arr, idx):
    """acc + w * arr[idx:idx + 4] (acc a 4-tuple)."""
    sig = _T4(_T4, types.float64, arr, idx)

    def codegen(context, builder, signature, args):
        acc_v, w_v, arr_v, idx_v = args
        v = builder.load(_vptr(context, builder, signature.args[2], arr_v, idx_v), align=8)
        return _to_tuple(context, builder, _fma(builder, _splat(builder, w_v), v, _to_vec(builder, acc_v)))

    return sig, codegen


@intrinsic
def _take_next(typingctx, counter):
    """Atomically counter[0] += 1 (int64 array); returns the value before (a work queue)."""
    sig = types.int64(counter)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [context.get_constant(types.intp, 0)],
                                       wraparound=False)
        return builder.atomic_rmw("add", ptr, ir.Constant(ir.IntType(64), 1), "seq_cst")

    return sig, codegen


@jit.inline
def _axis_weights(x, kid, w):
    """1-D weights of the stencil of a point at ``x`` along one axis into ``w`` (3 or 4);
    returns the padded index of the first stencil node. Roma 3-point from its moment
    conditions (sum w = 1, sum r w = 0: one square root), Peskin 4-point from ``_phi``."""
    if kid == 0:
        p = math.floor(x)
        r1 = p + 0.5 - x
        w1 = (1.0 + math.sqrt(1.0 - 3.0 * r1 * r1)) / 3.0
        w[0] = 0.5 * (1.0 - w1 + r1)
        w[1] = w1
        w[2] = 0.5 * (1.0 - w1 - r1)
        return int(p)
    base = int(math.floor(x + 0.5)) - 1
    for s in range(4):
        w[s] = _phi((base + s - 0.5) - x, 1)
    return base


@jit.inline
def _w3(x):
    """Roma 3-point weights along one axis as scalars: (first node, w0, w1, w2) (as
    :func:`_axis_weights`)."""
    p = math.floor(x)
    r1 = p + 0.5 - x
    w1 = (1.0 + math.sqrt(1.0 - 3.0 * r1 * r1)) / 3.0
    return int(p), 0.5 * (1.0 - w1 + r1), w1, 0.5 * (1.0 - w1 - r1)


@jit.inline
def _padded_index(p, n, periodic):
    """Padded index p (1..n inside) of one axis wrapped when the axis is periodic, and whether it
    lies in the interior."""
    if periodic != 0:
        return (p - 1) % n + 1, True
    return p, 1 <= p <= n


@jit.parallel
def _footprints(c, ext, r_m, hw, R_in, B, dims, periodic, NY, o, row_id, xa, xb):
    """Box origin ``o`` (nsph, 3) of every sphere and, per box row (dz, dy), the physical row
    (z * NY + y, -1 outside the interior) and the box-local x-interval [xa, xb] (empty when
    xa > xb) of the nodes the sphere may touch: stencil nodes of markers on the shell of radius
    r_m (within hw of a marker along every axis) and cells within R_in of the centre. Nodes
    outside the interior (rows with row_id -1, x beyond the walls) stay in the intervals: they
    map to the dummy slot."""
    nsph = c.shape[0]
    eps = 1e-9
    for i in prange(nsph):
        for k in range(3):
            o[i, k] = int(math.ceil(c[i, k] + 0.5 - ext))
        for dz in range(B):
            Dz = o[i, 2] + dz - 0.5 - c[i, 2]
            pz, okz = _padded_index(o[i, 2] + dz, dims[2], periodic[2])
            for dy in range(B):
                Dy = o[i, 1] + dy - 0.5 - c[i, 1]
                py, oky = _padded_index(o[i, 1] + dy, dims[1], periodic[1])
                ok = okz and oky
                half = -1.0
                ey = max(abs(Dy) - hw, 0.0)
                ez = max(abs(Dz) - hw, 0.0)
                q = (r_m + eps) ** 2 - ey * ey - ez * ez
                if q >= 0.0:
                    half = hw + math.sqrt(q) + eps
                q = R_in * R_in - Dy * Dy - Dz * Dz
                if q > 0.0:
                    half = max(half, math.sqrt(q) + eps)
                a = 0
                b = -1
                if half >= 0.0:
                    a = max(int(math.ceil(c[i, 0] + 0.5 - half)) - o[i, 0], 0)
                    b = min(int(math.floor(c[i, 0] + 0.5 + half)) - o[i, 0], B - 1)
                row_id[i, dz, dy] = pz * NY + py if (ok and a <= b) else -1
                xa[i, dz, dy] = a
                xb[i, dz, dy] = b


@jit.kernel
def _merge_runs(row_id, xa, xb, o, nx, per_x, nrows, sph_cl, ncl, cnt, ent_s, ent_l, ent_c,
                run_row, run_x0, run_len, run_base, run_cl, row_first):
    """Merge the footprint intervals of all spheres into x-runs of distinct nodes, row by row
    (circularly when x is periodic). Returns (number of runs, number of slots K). Runs are
    sorted by row; ``row_first`` (nrows + 1) indexes them per row. The slots are numbered
    cluster by cluster (``sph_cl``: cluster of each sphere; a run belongs to the cluster of its
    first interval), so that the data of a cluster is contiguous."""
    nsph, B = row_id.shape[0], row_id.shape[1]
    for r in range(nrows + 1):
        cnt[r] = 0
    for i in range(nsph):
        for dz in range(B):
            for dy in range(B):
                r = row_id[i, dz, dy]
                if r >= 0:
                    cnt[r + 1] += 1
    for r in range(nrows):
        cnt[r + 1] += cnt[r]
    fill = row_first  # used as a fill pointer, rebuilt below
    for r in range(nrows):
        fill[r] = cnt[r]
    for i in range(nsph):
        for dz in range(B):
            for dy in range(B):
                r = row_id[i, dz, dy]
                if r < 0:
                    continue
                pa = o[i, 0] + xa[i, dz, dy]
                ln = xb[i, dz, dy] - xa[i, dz, dy] + 1
                if per_x:
                    pa = (pa - 1) % nx + 1
                    ln = min(ln, nx)
                else:
                    pb = min(pa + ln - 1, nx)
                    pa = max(pa, 1)
                    ln = pb - pa + 1
                    if ln <= 0:
                        ln = 0
                        pa = 1
                p = fill[r]
                ent_s[p] = pa
                ent_l[p] = ln
                ent_c[p] = sph_cl[i]
                fill[r] = p + 1
    nr = 0
    K = 0
    for r in range(nrows):
        lo, hi = cnt[r], cnt[r + 1]
        row_first[r] = nr
        # drop empty entries (intervals entirely beyond a wall along x)
        q = lo
        for p in range(lo, hi):
            if ent_l[p] > 0:
                ent_s[q] = ent_s[p]
                ent_l[q] = ent_l[p]
                ent_c[q] = ent_c[p]
                q += 1
        hi = q
        if hi == lo:
            continue
        # insertion sort of the row's intervals by start
        for p in range(lo + 1, hi):
            s, ln, cl = ent_s[p], ent_l[p], ent_c[p]
            q = p - 1
            while q >= lo and ent_s[q] > s:
                ent_s[q + 1] = ent_s[q]
                ent_l[q + 1] = ent_l[q]
                ent_c[q + 1] = ent_c[q]
                q -= 1
            ent_s[q + 1] = s
            ent_l[q + 1] = ln
            ent_c[q + 1] = cl
        first = nr
        s0 = ent_s[lo]
        e0 = s0 + ent_l[lo] - 1
        c0 = ent_c[lo]
        for p in range(lo + 1, hi):
            s = ent_s[p]
            e = s + ent_l[p] - 1
            if s <= e0 + 1:
                e0 = max(e0, e)
            else:
                run_row[nr] = r
                run_x0[nr] = s0
                run_len[nr] = e0 - s0 + 1
                run_cl[nr] = c0
                nr += 1
                s0, e0, c0 = s, e, ent_c[p]
        run_row[nr] = r
        run_x0[nr] = s0
        run_len[nr] = e0 - s0 + 1
        run_cl[nr] = c0
        nr += 1
        if per_x:
            # the last run may pass x = nx: fold the runs it reaches at the start of the row
            last = nr - 1
            while last > first and run_x0[last] + run_len[last] - 1 - nx >= run_x0[first] - 1:
                e = max(run_x0[last] + run_len[last] - 1, run_x0[first] + run_len[first] - 1 + nx)
                run_len[last] = e - run_x0[last] + 1
                for q in range(first, last):
                    run_row[q] = run_row[q + 1]
                    run_x0[q] = run_x0[q + 1]
                    run_len[q] = run_len[q + 1]
                    run_cl[q] = run_cl[q + 1]
                last -= 1
                nr -= 1
            if run_len[last] >= nx:  # the whole row
                run_x0[last] = 1
                run_len[last] = nx
    row_first[nrows] = nr
    # slot bases, cluster by cluster
    start = np.zeros(ncl + 1, dtype=np.int64)
    for q in range(nr):
        start[run_cl[q] + 1] += run_len[q]
    for k in range(ncl):
        start[k + 1] += start[k]
    for q in range(nr):
        run_base[q] = start[run_cl[q]]
        start[run_cl[q]] += run_len[q]
    K = start[ncl] if ncl > 0 else 0
    for q in range(nr):
        K = max(K, run_base[q] + run_len[q])
    return nr, K


@jit.parallel
def _fill_boxes(row_id, xa, xb, o, nx, per_x, run_x0, run_len, run_base, row_first, dummy, Tbox):
    """Slot of every node of the footprint of every sphere's box (``dummy`` for the nodes
    outside the fluid interior; the rest of the box is not used)."""
    nsph, B = row_id.shape[0], row_id.shape[1]
    for i in prange(nsph):
        for dz in range(B):
            for dy in range(B):
                t = (dz * B + dy) * B
                r = row_id[i, dz, dy]
                a0, b0 = xa[i, dz, dy], xb[i, dz, dy]
                if r < 0:
                    for dx in range(a0, b0 + 1):
                        Tbox[i, t + dx] = dummy
                    continue
                a, b = a0, b0
                if not per_x:  # only the nodes 1..nx have slots
                    a = max(a, 1 - o[i, 0])
                    b = min(b, nx - o[i, 0])
                    for dx in range(a0, min(a, b0 + 1)):
                        Tbox[i, t + dx] = dummy
                    for dx in range(max(b + 1, a0), b0 + 1):
                        Tbox[i, t + dx] = dummy
                    if a > b:
                        continue
                pa = o[i, 0] + a
                if per_x:
                    pa = (pa - 1) % nx + 1
                q = row_first[r]
                while q < row_first[r + 1] - 1:
                    d = pa - run_x0[q]
                    if per_x and d < 0:
                        d += nx
                    if 0 <= d < run_len[q]:
                        break
                    q += 1
                d = pa - run_x0[q]
                if per_x and d < 0:
                    d += nx
                base = run_base[q]
                for dx in range(a, b + 1):
                    Tbox[i, t + dx] = base + d
                    d += 1
                    if per_x and d == nx:
                        d = 0


@jit.inline
def _velocity(j, inv_rho, hg):
    return (j + hg) * inv_rho


@jit.parallel
def _node_state(run_row, run_x0, run_len, run_base, NX, nx, per_x, solid, g, K, G, U):
    """Per slot: zero the solid nodes' moments; U = ((j + g/2) / rho, 1 / (2 rho)) (zeros at
    solid nodes and at the dummy slot K)."""
    hx, hy, hz = 0.5 * g[0], 0.5 * g[1], 0.5 * g[2]
    for r in prange(run_row.size):
        row = run_row[r]
        px = run_x0[r]
        k = run_base[r]
        for i in range(run_len[r]):
            if solid[row * NX + px]:
                for c in range(4):
                    G[k, c] = 0.0
                    U[k, c] = 0.0
            else:
                inv = 1.0 / G[k, 3]
                U[k, 0] = _velocity(G[k, 0], inv, hx)
                U[k, 1] = _velocity(G[k, 1], inv, hy)
                U[k, 2] = _velocity(G[k, 2], inv, hz)
                U[k, 3] = 0.5 * inv
            k += 1
            px += 1
            if per_x and px > nx:
                px = 1
    for c in range(4):
        G[K, c] = 0.0
        U[K, c] = 0.0


@intrinsic
def _vspread(typingctx, arr, idx, w, f):
    """arr[idx:idx + 4] += (w * arr[idx + 3]) * f (f a 4-tuple with f[3] = 0: the h lane is kept)."""
    sig = types.void(arr, idx, types.float64, _T4)

    def codegen(context, builder, signature, args):
        arr_v, idx_v, w_v, f_v = args
        p = _vptr(context, builder, signature.args[0], arr_v, idx_v)
        v = builder.load(p, align=8)
        h = builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(_I32, 4), [3, 3, 3, 3]))
        s = builder.fmul(_splat(builder, w_v), h)
        builder.store(_fma(builder, s, _to_vec(builder, f_v), v), p, align=8)
        return context.get_dummy_value()

    return sig, codegen


@jit.kernel
def _clusters(n, npair, pi, pj, ps, c, cut_nb, sph_agg, n_agg, implicit, cl_of, cl_first, cl_sph, nb_first,
              nb_list, nb_shift):
    """Clusters of spheres whose stencils may share nodes (pairs of the list) or that belong to
    one agglomerate (union-find). Returns the number of clusters; ``cl_of`` (n,) cluster of each
    sphere, ``cl_first``/``cl_sph`` the spheres of each cluster; ``nb_*`` the pairs closer than
    ``cut_nb`` per sphere (whose markers may reach its inner cells)."""
    parent = np.arange(n)
    for q in range(npair):
        a, b = find_root(parent, pi[q]), find_root(parent, pj[q])
        if a != b:
            parent[max(a, b)] = min(a, b)
    if implicit:
        first = np.full(n_agg, -1)
        for i in range(n):
            a = sph_agg[i]
            if first[a] < 0:
                first[a] = i
            else:
                r1, r2 = find_root(parent, first[a]), find_root(parent, i)
                if r1 != r2:
                    parent[max(r1, r2)] = min(r1, r2)
    ncl = 0
    label = np.full(n, -1)
    for i in range(n):
        r = find_root(parent, i)
        if label[r] < 0:
            label[r] = ncl
            ncl += 1
        cl_of[i] = label[r]
    for k in range(ncl + 1):
        cl_first[k] = 0
    for i in range(n):
        cl_first[cl_of[i] + 1] += 1
    for k in range(ncl):
        cl_first[k + 1] += cl_first[k]
    fill = cl_first[:ncl].copy()
    for i in range(n):
        cl_sph[fill[cl_of[i]]] = i
        fill[cl_of[i]] += 1
    # neighbours for the cross entries, grouped by target sphere
    cut2 = cut_nb * cut_nb
    for i in range(n + 1):
        nb_first[i] = 0
    keep = np.zeros(npair, dtype=np.bool_)
    for q in range(npair):
        i, j = pi[q], pj[q]
        d2 = 0.0
        for k in range(3):
            d = c[j, k] + ps[q, k] - c[i, k]
            d2 += d * d
        if cut_nb > 0.0 and d2 < cut2:
            keep[q] = True
            nb_first[i + 1] += 1
    for i in range(n):
        nb_first[i + 1] += nb_first[i]
    fill = nb_first[:n].copy()
    for q in range(npair):
        if keep[q]:
            i = pi[q]
            nb_list[fill[i]] = pj[q]
            for k in range(3):
                nb_shift[fill[i], k] = ps[q, k]
            fill[i] += 1
    return ncl


@jit.parallel
def _count_cross(c, offs, nb_first, nb_list, nb_shift, hw, R_in, x_first, cand):
    """The markers of the neighbours whose stencil box (half-width hw) reaches the ball of radius
    R_in around each sphere, whose stencils may reach its cells: their number x_first[i + 1],
    and themselves, as p NL + j (marker j of neighbour p of the list), from cand[nb_first[i] NL]
    on (for :func:`_cross_sphere`)."""
    nsph = c.shape[0]
    NL = offs.shape[0]
    cut2 = R_in * R_in
    for i in prange(nsph):
        n = 0
        base = nb_first[i] * NL
        for p in range(nb_first[i], nb_first[i + 1]):
            jn = nb_list[p]
            for j in range(NL):
                d2 = 0.0
                for k in range(3):
                    d = abs(c[jn, k] + offs[j, k] + nb_shift[p, k] - c[i, k]) - hw
                    if d > 0.0:
                        d2 += d * d
                if d2 < cut2:
                    cand[base + n] = p * NL + j
                    n += 1
        x_first[i + 1] = n


@jit.kernel
def _setup_sphere(i, c, offs, o, B, Tbox, xa, xb, G, g, R, inner, kid, box, arow, W, T0, mnorm, rm, gam, beta,
                  P0, L0, vol):
    """Sphere i, once per step. Its footprint goes into a thread-private box with, per node,
    (rho, fluid mask, alpha, -, alpha (x - c_i), -) (lanes 3 and 7 are never written: they stay
    zero from the allocation, and no sum uses them) (alpha: volume fraction of the cell inside the
    sphere of radius R, level set over the 8 corners; zero without ``inner``), and per box row
    (dz, dy) the x-range of its nodes with alpha != 0 (``arow[2 (dz B + dy)]``, ``+ 1``; empty:
    B, -1), where the cross entries have to look. From it: the
    inner-fluid momentum before forcing ``P0``, ``L0`` (sum alpha (j + g), about the centre) and
    the inner volume; per marker its stencil (box-local origin ``T0``, 1-D weights ``W`` =
    (wx, wy, norm * wz), norm = 1 / sum of its weights over fluid nodes), ``mnorm``, the
    interpolated density ``rm``, the weighted inner fraction of its stencil and its moment
    ``gam[m] = (sum w alpha, sum w alpha (x - c_i))`` (the inner cells' share of a spread force
    F_m is gam F_m), and ``beta = 1 - gam`` (the neighbours' cells are subtracted later)."""
    NL = offs.shape[0]
    S1 = 3 if kid == 0 else 4
    wx = np.empty(4)
    wy = np.empty(4)
    wz = np.empty(4)
    cx, cy, cz = c[i, 0], c[i, 1], c[i, 2]
    ox, oy, oz = o[i, 0], o[i, 1], o[i, 2]
    # level set at the cell corners (integer positions o + d - 1, d = 0..B), where a cell that
    # straddles the surface can need it
    B1 = B + 1
    phi = box[8 * B * B * B:]
    Ro = R + HALF_DIAG
    Ri = R - HALF_DIAG
    far = (R + 2.0 * HALF_DIAG + 0.01) ** 2
    if inner:
        for kz in range(B1):
            Z = oz + kz - 1 - cz
            for ky in range(B1):
                Y = oy + ky - 1 - cy
                yz = Y * Y + Z * Z
                if yz >= far:
                    continue
                t = (kz * B1 + ky) * B1
                for kx in range(B1):
                    X = ox + kx - 1 - cx
                    phi[t + kx] = math.sqrt(X * X + yz) - R
    p0 = 0.0
    p1 = 0.0
    p2 = 0.0
    l0 = 0.0
    l1 = 0.0
    l2 = 0.0
    v = 0.0
    for dz in range(B):
        Dz = oz + dz - 0.5 - cz
        for dy in range(B):
            Dy = oy + dy - 0.5 - cy
            t = (dz * B + dy) * B
            alo = B
            ahi = -1
            for dx in range(xa[i, dz, dy], xb[i, dz, dy] + 1):
                k = Tbox[i, t + dx]
                rho = G[k, 3]
                q = (t + dx) * 8
                box[q] = rho
                box[q + 1] = 1.0 if rho != 0.0 else 0.0
                a = 0.0
                Dx = ox + dx - 0.5 - cx
                if inner and rho != 0.0:
                    d2 = Dx * Dx + Dy * Dy + Dz * Dz
                    if d2 <= Ri * Ri and Ri > 0.0:
                        a = 1.0
                    elif d2 < Ro * Ro:
                        # volume fraction from the 8 corners (Kempe & Froehlich)
                        neg = 0.0
                        tot = 0.0
                        for kz in range(2):
                            for ky in range(2):
                                tc = ((dz + kz) * B1 + dy + ky) * B1 + dx
                                for kx in range(2):
                                    ph = phi[tc + kx]
                                    tot += abs(ph)
                                    if ph < 0.0:
                                        neg -= ph
                        a = neg / tot if neg != 0.0 else 0.0
                    if a != 0.0:
                        alo = min(alo, dx)
                        ahi = dx
                        mx = a * (G[k, 0] + g[0])
                        my = a * (G[k, 1] + g[1])
                        mz = a * (G[k, 2] + g[2])
                        p0 += mx
                        p1 += my
                        p2 += mz
                        l0 += Dy * mz - Dz * my
                        l1 += Dz * mx - Dx * mz
                        l2 += Dx * my - Dy * mx
                        v += a
                box[q + 2] = a
                box[q + 4] = a * Dx
                box[q + 5] = a * Dy
                box[q + 6] = a * Dz
            arow[2 * (dz * B + dy)] = alo
            arow[2 * (dz * B + dy) + 1] = ahi
    P0[i, 0], P0[i, 1], P0[i, 2] = p0, p1, p2
    L0[i, 0], L0[i, 1], L0[i, 2] = l0, l1, l2
    vol[i] = v
    for j in range(NL):
        m = i * NL + j
        z4 = (0.0, 0.0, 0.0, 0.0)
        s1 = z4
        s2 = z4
        if kid == 0:
            bx, wx0, wx1, wx2 = _w3(cx + offs[j, 0])
            by, wy0, wy1, wy2 = _w3(cy + offs[j, 1])
            bz, wz0, wz1, wz2 = _w3(cz + offs[j, 2])
            wx[0], wx[1], wx[2] = wx0, wx1, wx2
            wy[0], wy[1], wy[2] = wy0, wy1, wy2
            wz[0], wz[1], wz[2] = wz0, wz1, wz2
            t0 = ((bz - oz) * B + by - oy) * B + bx - ox
            # three accumulators per channel group (one per x-offset), weighted by wx at the end
            a0 = z4
            a1 = z4
            a2 = z4
            b0 = z4
            b1 = z4
            b2 = z4
            for cc in range(3):
                wzc = wz0 if cc == 0 else (wz1 if cc == 1 else wz2)
                for bb in range(3):
                    wzy = wzc * (wy0 if bb == 0 else (wy1 if bb == 1 else wy2))
                    q = np.uint64(t0 + (cc * B + bb) * B) * np.uint64(8)
                    a0 = _vfma(a0, wzy, box, q)
                    a1 = _vfma(a1, wzy, box, q + np.uint64(8))
                    a2 = _vfma(a2, wzy, box, q + np.uint64(16))
                    if inner:
                        b0 = _vfma(b0, wzy, box, q + np.uint64(4))
                        b1 = _vfma(b1, wzy, box, q + np.uint64(12))
                        b2 = _vfma(b2, wzy, box, q + np.uint64(20))
            s1 = (wx0 * a0[0] + wx1 * a1[0] + wx2 * a2[0], wx0 * a0[1] + wx1 * a1[1] + wx2 * a2[1],
                  wx0 * a0[2] + wx1 * a1[2] + wx2 * a2[2], 0.0)
            s2 = (wx0 * b0[0] + wx1 * b1[0] + wx2 * b2[0], wx0 * b0[1] + wx1 * b1[1] + wx2 * b2[1],
                  wx0 * b0[2] + wx1 * b1[2] + wx2 * b2[2], 0.0)
        else:
            bx = _axis_weights(cx + offs[j, 0], kid, wx) - ox
            by = _axis_weights(cy + offs[j, 1], kid, wy) - oy
            bz = _axis_weights(cz + offs[j, 2], kid, wz) - oz
            t0 = (bz * B + by) * B + bx
            for cc in range(S1):
                for bb in range(S1):
                    wzy = wz[cc] * wy[bb]
                    row = t0 + (cc * B + bb) * B
                    for a in range(S1):
                        ww = wzy * wx[a]
                        q = (row + a) * 8
                        s1 = _vfma(s1, ww, box, q)
                        if inner:
                            s2 = _vfma(s2, ww, box, q + 4)
        nm = 1.0 / s1[1] if s1[1] > 0.0 else 0.0
        mnorm[m] = nm
        rm[m] = nm * s1[0]
        T0[m] = t0
        for a in range(S1):
            W[m, a] = wx[a]
            W[m, S1 + a] = wy[a]
            W[m, 2 * S1 + a] = nm * wz[a]
        gam[m, 0] = nm * s1[2]
        gam[m, 1] = nm * s2[0]
        gam[m, 2] = nm * s2[1]
        gam[m, 3] = nm * s2[2]
        beta[m] = 1.0 - nm * s1[2]


@jit.kernel
def _cross_sphere(i, c, offs, o, B, arow, kid, box, nb_first, nb_list, nb_shift, cand, x_first, x_m, x_g):
    """The markers of the neighbours of sphere i whose stencils reach its cells (alpha in the box
    of :func:`_setup_sphere`, looked at only where it is non-zero, ``arow``): per entry the
    marker and (sum w alpha, sum w alpha (x - c_i)), not yet normalised (the markers' norms come
    from their own spheres). The markers are those that :func:`_count_cross` listed in ``cand``."""
    NL = offs.shape[0]
    S1 = 3 if kid == 0 else 4
    wx = np.empty(4)
    wy = np.empty(4)
    wz = np.empty(4)
    ox, oy, oz = o[i, 0], o[i, 1], o[i, 2]
    base = nb_first[i] * NL
    for q in range(x_first[i], x_first[i + 1]):
        code = cand[base + q - x_first[i]]
        p = code // NL
        j = code - p * NL
        jn = nb_list[p]
        # stencil of marker m of sphere jn in sphere i's frame (integer image shift)
        bx = _axis_weights(c[jn, 0] + offs[j, 0], kid, wx) + nb_shift[p, 0] - ox
        by = _axis_weights(c[jn, 1] + offs[j, 1], kid, wy) + nb_shift[p, 1] - oy
        bz = _axis_weights(c[jn, 2] + offs[j, 2], kid, wz) + nb_shift[p, 2] - oz
        s = (0.0, 0.0, 0.0, 0.0)
        s0 = 0.0
        for cc in range(max(0, -bz), min(S1, B - bz)):
            z = bz + cc
            for bb in range(max(0, -by), min(S1, B - by)):
                y = by + bb
                # the stencil row where i's alpha is non-zero (the rest adds exact zeros)
                lo = max(bx, arow[2 * (z * B + y)])
                hi = min(bx + S1 - 1, arow[2 * (z * B + y) + 1])
                if lo > hi:
                    continue
                wzy = wz[cc] * wy[bb]
                t = (z * B + y) * B
                for x in range(lo, hi + 1):
                    ww = wzy * wx[x - bx]
                    qb = np.uint64(t + x) * np.uint64(8)
                    s0 += ww * box[qb + np.uint64(2)]
                    s = _vfma(s, ww, box, qb + np.uint64(4))
        x_m[q] = jn * NL + j
        x_g[q, 0] = s0
        x_g[q, 1] = s[0]
        x_g[q, 2] = s[1]
        x_g[q, 3] = s[2]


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
        wz = W[m, 6 + cc]
        for bb in range(3):
            wzy = wz * W[m, 3 + bb]
            r = np.uint64(t0 + (cc * B + bb) * B)
            a0 = _vfma(a0, wzy, Uf, np.uint64(Tb[r]) * u4)
            a1 = _vfma(a1, wzy, Uf, np.uint64(Tb[r + np.uint64(1)]) * u4)
            a2 = _vfma(a2, wzy, Uf, np.uint64(Tb[r + np.uint64(2)]) * u4)
    wx0, wx1, wx2 = W[m, 0], W[m, 1], W[m, 2]
    return (wx0 * a0[0] + wx1 * a1[0] + wx2 * a2[0], wx0 * a0[1] + wx1 * a1[1] + wx2 * a2[1],
            wx0 * a0[2] + wx1 * a1[2] + wx2 * a2[2], 0.0)


@jit.inline
def _gather_any(Uf, Tb, W, m, t0, B, S1):
    acc = (0.0, 0.0, 0.0, 0.0)
    for cc in range(S1):
        wz = W[m, 2 * S1 + cc]
        for bb in range(S1):
            wzy = wz * W[m, S1 + bb]
            r = t0 + (cc * B + bb) * B
            for a in range(S1):
                acc = _vfma(acc, wzy * W[m, a], Uf, np.int64(Tb[r + a]) * 4)
    return acc


@jit.inline
def _scatter3(Uf, Tb, W, m, t0, B, f4):
    """Roma kernel: U += w h f at the 27 stencil nodes (h = U[3] = 1 / (2 rho))."""
    wx0, wx1, wx2 = W[m, 0], W[m, 1], W[m, 2]
    u4 = np.uint64(4)
    for cc in range(3):
        wz = W[m, 6 + cc]
        for bb in range(3):
            wzy = wz * W[m, 3 + bb]
            r = np.uint64(t0 + (cc * B + bb) * B)
            _vspread(Uf, np.uint64(Tb[r]) * u4, wzy * wx0, f4)
            _vspread(Uf, np.uint64(Tb[r + np.uint64(1)]) * u4, wzy * wx1, f4)
            _vspread(Uf, np.uint64(Tb[r + np.uint64(2)]) * u4, wzy * wx2, f4)


@jit.inline
def _scatter_any(Uf, Tb, W, m, t0, B, S1, f4):
    for cc in range(S1):
        wz = W[m, 2 * S1 + cc]
        for bb in range(S1):
            wzy = wz * W[m, S1 + bb]
            r = t0 + (cc * B + bb) * B
            for a in range(S1):
                _vspread(Uf, np.int64(Tb[r + a]) * 4, wzy * W[m, a], f4)


@jit.kernel
def _interp_sphere(i, offs, B, Tb, Uf, kid, W, T0, V0, V1, V2, W0, W1, W2, want_slip, e, slip, implicit, rm,
                   beta, dV, first, esum, csum):
    """Interpolate the velocity at the markers of sphere i, slip e = U_d - U_m (target
    V + W x off); for implicit coupling the right-hand side sums of the body solve, esum[i] =
    (sum c e, sum c off x e) with c = 2 rho_m beta dV, and on the ``first`` pass the matrix
    sums csum[i] = (sum c, sum c off, sum c off off^T (xx, yy, zz, xy, xz, yz))."""
    NL = offs.shape[0]
    S1 = 3 if kid == 0 else 4
    e0 = 0.0
    e1 = 0.0
    e2 = 0.0
    t0_ = 0.0
    t1_ = 0.0
    t2_ = 0.0
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    c3 = 0.0
    q0 = 0.0
    q1 = 0.0
    q2 = 0.0
    q3 = 0.0
    q4 = 0.0
    q5 = 0.0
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
def _spread_sphere(i, warm, offs, B, Tb, Uf, kid, W, T0, rm, e, X0, X1, X2, X3, X4, X5, ax, ay, az, Fm0, Fm,
                   dFm, gam, dV, sums):
    """Add this pass's force increments dF of the markers of sphere i (``warm``: the previous
    step's marker forces Fm0; else 2 rho_m (e + the body's response X at the marker, arm
    (ax, ay, az) + offset)) and spread them into the node velocities, U += w dF dV h. sums[i]:
    (sum dF, sum off x dF, sum gam dF, sum gam_vec x dF) for the load increments."""
    NL = offs.shape[0]
    S1 = 3 if kid == 0 else 4
    sf0 = 0.0
    sf1 = 0.0
    sf2 = 0.0
    st0 = 0.0
    st1 = 0.0
    st2 = 0.0
    gf0 = 0.0
    gf1 = 0.0
    gf2 = 0.0
    gt0 = 0.0
    gt1 = 0.0
    gt2 = 0.0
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
        sf0 += fx
        sf1 += fy
        sf2 += fz
        st0 += oy * fz - oz * fy
        st1 += oz * fx - ox * fz
        st2 += ox * fy - oy * fx
        g0, g1, g2, g3 = gam[m, 0], gam[m, 1], gam[m, 2], gam[m, 3]
        gf0 += g0 * fx
        gf1 += g0 * fy
        gf2 += g0 * fz
        gt0 += g2 * fz - g3 * fy
        gt1 += g3 * fx - g1 * fz
        gt2 += g1 * fy - g2 * fx
        f4 = (dV * fx, dV * fy, dV * fz, 0.0)
        if kid == 0:
            _scatter3(Uf, Tb, W, m, T0[m], B, f4)
        else:
            _scatter_any(Uf, Tb, W, m, T0[m], B, S1, f4)
    sums[i, 0], sums[i, 1], sums[i, 2] = sf0, sf1, sf2
    sums[i, 3], sums[i, 4], sums[i, 5] = st0, st1, st2
    sums[i, 6], sums[i, 7], sums[i, 8] = gf0, gf1, gf2
    sums[i, 9], sums[i, 10], sums[i, 11] = gt0, gt1, gt2


@jit.kernel
def _assemble_body(a, s_first, s_last, arm, mass, Iw, csum, A0):
    """The 6x6 matrix of agglomerate a (spheres s_first..s_last - 1): its mass and inertia plus
    the marker 'added mass' sums (see :func:`_interp_sphere`)."""
    for p in range(6):
        for q in range(6):
            A0[a, p, q] = 0.0
    for p in range(3):
        A0[a, p, p] = mass[a]
        for q in range(3):
            A0[a, 3 + p, 3 + q] = Iw[a, p, q]
    for i in range(s_first, s_last):
        ax, ay, az = arm[i, 0], arm[i, 1], arm[i, 2]
        C0 = csum[i, 0]
        # s = sum c r and Q = sum c r r^T, r = arm + off
        sx = C0 * ax + csum[i, 1]
        sy = C0 * ay + csum[i, 2]
        sz = C0 * az + csum[i, 3]
        Qxx = C0 * ax * ax + 2.0 * ax * csum[i, 1] + csum[i, 4]
        Qyy = C0 * ay * ay + 2.0 * ay * csum[i, 2] + csum[i, 5]
        Qzz = C0 * az * az + 2.0 * az * csum[i, 3] + csum[i, 6]
        Qxy = C0 * ax * ay + ax * csum[i, 2] + ay * csum[i, 1] + csum[i, 7]
        Qxz = C0 * ax * az + ax * csum[i, 3] + az * csum[i, 1] + csum[i, 8]
        Qyz = C0 * ay * az + ay * csum[i, 3] + az * csum[i, 2] + csum[i, 9]
        tr = Qxx + Qyy + Qzz
        for p in range(3):
            A0[a, p, p] += C0
        A0[a, 0, 4] += sz
        A0[a, 0, 5] -= sy
        A0[a, 1, 3] -= sz
        A0[a, 1, 5] += sx
        A0[a, 2, 3] += sy
        A0[a, 2, 4] -= sx
        A0[a, 3, 1] -= sz
        A0[a, 3, 2] += sy
        A0[a, 4, 0] += sz
        A0[a, 4, 2] -= sx
        A0[a, 5, 0] -= sy
        A0[a, 5, 1] += sx
        A0[a, 3, 3] += tr - Qxx
        A0[a, 4, 4] += tr - Qyy
        A0[a, 5, 5] += tr - Qzz
        A0[a, 3, 4] -= Qxy
        A0[a, 4, 3] -= Qxy
        A0[a, 3, 5] -= Qxz
        A0[a, 5, 3] -= Qxz
        A0[a, 4, 5] -= Qyz
        A0[a, 5, 4] -= Qyz


@jit.kernel
def _solve_body(a, s_first, s_last, arm, esum, A0, x):
    """x[a]: the body's response for this pass's right-hand side -(sum c e, sum c r x e)."""
    bb = np.zeros(6)
    for i in range(s_first, s_last):
        ax, ay, az = arm[i, 0], arm[i, 1], arm[i, 2]
        E0x, E0y, E0z = esum[i, 0], esum[i, 1], esum[i, 2]
        bb[0] -= E0x
        bb[1] -= E0y
        bb[2] -= E0z
        bb[3] -= esum[i, 3] + ay * E0z - az * E0y
        bb[4] -= esum[i, 4] + az * E0x - ax * E0z
        bb[5] -= esum[i, 5] + ax * E0y - ay * E0x
    A = A0[a].copy()
    _solve6(A, bb, x[a])


@jit.kernel
def _apply_loads(i, dV, sums, x_first, x_m, x_g, dFm, implicit, sph_agg, arm, mass, Iinv, va, wa,
                 Fsph, Tsph, Fibm, Tibm, Fin, Tin):
    """Exact load increments of sphere i for this pass (minus its marker forces, plus the share of
    the spread force on its inner cells: its own markers' and, through the cross entries, its
    neighbours'); for implicit coupling move its agglomerate's end-of-step velocities."""
    gf0 = sums[i, 6]
    gf1 = sums[i, 7]
    gf2 = sums[i, 8]
    gt0 = sums[i, 9]
    gt1 = sums[i, 10]
    gt2 = sums[i, 11]
    for q in range(x_first[i], x_first[i + 1]):
        m = x_m[q]
        fx, fy, fz = dFm[m, 0], dFm[m, 1], dFm[m, 2]
        g0, g1, g2, g3 = x_g[q, 0], x_g[q, 1], x_g[q, 2], x_g[q, 3]
        gf0 += g0 * fx
        gf1 += g0 * fy
        gf2 += g0 * fz
        gt0 += g2 * fz - g3 * fy
        gt1 += g3 * fx - g1 * fz
        gt2 += g1 * fy - g2 * fx
    dfx = dV * (gf0 - sums[i, 0])
    dfy = dV * (gf1 - sums[i, 1])
    dfz = dV * (gf2 - sums[i, 2])
    dtx = dV * (gt0 - sums[i, 3])
    dty = dV * (gt1 - sums[i, 4])
    dtz = dV * (gt2 - sums[i, 5])
    Fsph[i, 0] += dfx
    Fsph[i, 1] += dfy
    Fsph[i, 2] += dfz
    Tsph[i, 0] += dtx
    Tsph[i, 1] += dty
    Tsph[i, 2] += dtz
    for k in range(3):
        Fibm[i, k] -= dV * sums[i, k]
        Tibm[i, k] -= dV * sums[i, 3 + k]
    Fin[i, 0] += dV * gf0
    Fin[i, 1] += dV * gf1
    Fin[i, 2] += dV * gf2
    Tin[i, 0] += dV * gt0
    Tin[i, 1] += dV * gt1
    Tin[i, 2] += dV * gt2
    if implicit:
        a = sph_agg[i]
        tx = dtx + arm[i, 1] * dfz - arm[i, 2] * dfy
        ty = dty + arm[i, 2] * dfx - arm[i, 0] * dfz
        tz = dtz + arm[i, 0] * dfy - arm[i, 1] * dfx
        va[a, 0] += dfx / mass[a]
        va[a, 1] += dfy / mass[a]
        va[a, 2] += dfz / mass[a]
        for k in range(3):
            wa[a, k] += Iinv[a, k, 0] * tx + Iinv[a, k, 1] * ty + Iinv[a, k, 2] * tz


@jit.parallel
def _forcing(nwork, cl_order, next_cl, cl_first, cl_sph, c, offs, o, B, Tbox, xa, xb, G, U, g, R, inner, kid,
             scratch, scratch_rows, nb_first, nb_list, nb_shift, cand, x_first, x_m, x_g, W, T0, mnorm, rm,
             gam, beta, P0, L0, vol, Pp, Lp, have_prev, implicit, sph_agg, agg_first, arm, mass, Iw, Iinv, va, wa,
             vs, ws, warm, Fm0, Fm, dFm, e, slip, final_slip, n_iter, dV, esum, csum, sums, A0, xs, Fsph, Tsph,
             Fibm, Tibm, Fin, Tin):
    """The whole multi-direct forcing of one step, cluster by cluster (clusters share no stencil
    node, so each runs its setup and all its passes alone, on one thread, on data that stays in
    cache). ``nwork`` workers take the clusters in the order ``cl_order`` (largest first) from a
    shared queue (``next_cl[0]``, zero on entry), each as soon as it is free. See :class:`IBM`
    for the passes."""
    Uf = U.reshape(-1)
    for b in prange(nwork):
        box = scratch[numba.get_thread_id()]
        arow = scratch_rows[numba.get_thread_id()]
        for _ in range(cl_order.size):
            cq = _take_next(next_cl)
            if cq >= cl_order.size:
                break
            cl = cl_order[cq]
            s0, s1 = cl_first[cl], cl_first[cl + 1]
            for p in range(s0, s1):
                i = cl_sph[p]
                _setup_sphere(i, c, offs, o, B, Tbox, xa, xb, G, g, R, inner, kid, box, arow, W, T0, mnorm, rm, gam,
                              beta, P0, L0, vol)
                if inner:
                    _cross_sphere(i, c, offs, o, B, arow, kid, box, nb_first, nb_list, nb_shift, cand,
                                  x_first, x_m, x_g)
            for p in range(s0, s1):
                i = cl_sph[p]
                for q in range(x_first[i], x_first[i + 1]):
                    m = x_m[q]
                    nm = mnorm[m]
                    for k in range(4):
                        x_g[q, k] *= nm
                    beta[m] -= x_g[q, 0]
            # explicit part of the inner-fluid correction, and its effect on the bodies
            for p in range(s0, s1):
                i = cl_sph[p]
                for k in range(3):
                    Fsph[i, k] = P0[i, k] - Pp[i, k] if (inner and have_prev) else 0.0
                    Tsph[i, k] = L0[i, k] - Lp[i, k] if (inner and have_prev) else 0.0
                    Fibm[i, k] = 0.0
                    Tibm[i, k] = 0.0
                    Fin[i, k] = 0.0
                    Tin[i, k] = 0.0
                if implicit:
                    a = sph_agg[i]
                    Fx, Fy, Fz = Fsph[i, 0], Fsph[i, 1], Fsph[i, 2]
                    tx = Tsph[i, 0] + arm[i, 1] * Fz - arm[i, 2] * Fy
                    ty = Tsph[i, 1] + arm[i, 2] * Fx - arm[i, 0] * Fz
                    tz = Tsph[i, 2] + arm[i, 0] * Fy - arm[i, 1] * Fx
                    va[a, 0] += Fx / mass[a]
                    va[a, 1] += Fy / mass[a]
                    va[a, 2] += Fz / mass[a]
                    for k in range(3):
                        wa[a, k] += Iinv[a, k, 0] * tx + Iinv[a, k, 1] * ty + Iinv[a, k, 2] * tz
            if warm:
                for p in range(s0, s1):
                    i = cl_sph[p]
                    _spread_sphere(i, True, offs, B, Tbox[i], Uf, kid, W, T0, rm, e, 0.0, 0.0, 0.0, 0.0, 0.0,
                                   0.0, 0.0, 0.0, 0.0, Fm0, Fm, dFm, gam, dV, sums)
                for p in range(s0, s1):
                    _apply_loads(cl_sph[p], dV, sums, x_first, x_m, x_g, dFm, implicit, sph_agg, arm, mass, Iinv,
                                 va, wa, Fsph, Tsph, Fibm, Tibm, Fin, Tin)
            else:
                for p in range(s0, s1):
                    i = cl_sph[p]
                    for j in range(offs.shape[0]):
                        m = i * offs.shape[0] + j
                        Fm[m, 0] = 0.0
                        Fm[m, 1] = 0.0
                        Fm[m, 2] = 0.0
            for it in range(n_iter + 1):
                want_slip = it == n_iter or (it == n_iter - 1 and not final_slip)
                for p in range(s0, s1):
                    i = cl_sph[p]
                    if implicit:
                        a = sph_agg[i]
                        W0, W1, W2 = wa[a, 0], wa[a, 1], wa[a, 2]
                        V0 = va[a, 0] + W1 * arm[i, 2] - W2 * arm[i, 1]
                        V1 = va[a, 1] + W2 * arm[i, 0] - W0 * arm[i, 2]
                        V2 = va[a, 2] + W0 * arm[i, 1] - W1 * arm[i, 0]
                    else:
                        W0, W1, W2 = ws[i, 0], ws[i, 1], ws[i, 2]
                        V0, V1, V2 = vs[i, 0], vs[i, 1], vs[i, 2]
                    _interp_sphere(i, offs, B, Tbox[i], Uf, kid, W, T0, V0, V1, V2, W0, W1, W2, want_slip, e,
                                   slip, implicit, rm, beta, dV, it == 0, esum, csum)
                if it == n_iter:
                    break
                if implicit:
                    for p in range(s0, s1):
                        i = cl_sph[p]
                        a = sph_agg[i]
                        if i == agg_first[a]:
                            if it == 0:
                                _assemble_body(a, agg_first[a], agg_first[a + 1], arm, mass, Iw, csum, A0)
                            _solve_body(a, agg_first[a], agg_first[a + 1], arm, esum, A0, xs)
                for p in range(s0, s1):
                    i = cl_sph[p]
                    if implicit:
                        a = sph_agg[i]
                        _spread_sphere(i, False, offs, B, Tbox[i], Uf, kid, W, T0, rm, e, xs[a, 0], xs[a, 1],
                                       xs[a, 2], xs[a, 3], xs[a, 4], xs[a, 5], arm[i, 0], arm[i, 1], arm[i, 2],
                                       Fm0, Fm, dFm, gam, dV, sums)
                    else:
                        _spread_sphere(i, False, offs, B, Tbox[i], Uf, kid, W, T0, rm, e, 0.0, 0.0, 0.0, 0.0,
                                       0.0, 0.0, 0.0, 0.0, 0.0, Fm0, Fm, dFm, gam, dV, sums)
                for p in range(s0, s1):
                    _apply_loads(cl_sph[p], dV, sums, x_first, x_m, x_g, dFm, implicit, sph_agg, arm, mass, Iinv,
                                 va, wa, Fsph, Tsph, Fibm, Tibm, Fin, Tin)
                if it == n_iter - 1 and not final_slip:
                    break


@jit.parallel
def _scatter_runs(run_row, run_x0, run_len, run_base, NX, nx, per_x, N, solid, g, G, U, force):
    """Node force of the step into the dense (3, N) field on the runs: F = 2 rho (u - u0), the
    sum of all spread increments (u moved by F / (2 rho)); zero where no marker reached."""
    hx, hy, hz = 0.5 * g[0], 0.5 * g[1], 0.5 * g[2]
    for r in prange(run_row.size):
        row = run_row[r]
        px = run_x0[r]
        k = run_base[r]
        for i in range(run_len[r]):
            n = row * NX + px
            if not solid[n]:
                rho = G[k, 3]
                inv = 1.0 / rho
                f2 = 2.0 * rho
                force[n] = f2 * (U[k, 0] - _velocity(G[k, 0], inv, hx))
                force[N + n] = f2 * (U[k, 1] - _velocity(G[k, 1], inv, hy))
                force[2 * N + n] = f2 * (U[k, 2] - _velocity(G[k, 2], inv, hz))
            k += 1
            px += 1
            if per_x and px > nx:
                px = 1


@jit.parallel
def _clear_runs(run_row, run_x0, run_len, NX, nx, per_x, N, force):
    for r in prange(run_row.size):
        row = run_row[r]
        px = run_x0[r]
        for i in range(run_len[r]):
            n = row * NX + px
            force[n] = 0.0
            force[N + n] = 0.0
            force[2 * N + n] = 0.0
            px += 1
            if per_x and px > nx:
                px = 1


@jit.kernel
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
    ``Fm`` and ``slip`` are work buffers: valid until the call after next. ``n_clusters``: the
    number of independent clusters of spheres of the last call. ``timing``: set to a dict to
    collect the wall time of each stage of the step (seconds, accumulated under its name; for
    benchmarks).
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
        # footprint of a sphere: stencil nodes of its markers (within hw of the shell along every
        # axis) and its inner cells (within R + half a cell diagonal of the centre)
        self._hw = 0.5 * self.S1
        self._R_in = self.a_input + HALF_DIAG if inner == "lattice" else 0.0
        self._ext = max(self.r_marker + self._hw, self._R_in) + 1e-6
        self._B = int(math.floor(2.0 * self._ext)) + 2
        # reach of a marker's stencil into another sphere's inner cells
        self._cut_m = self._R_in + self._hw * math.sqrt(3.0) + 1e-6
        self._cut_nb = self.r_marker + self._cut_m
        # spheres closer than this may share stencil nodes (or reach each other's inner cells)
        self._cut_cl = max(2.0 * (self.r_marker + self._hw * math.sqrt(3.0)), self._cut_nb) + 1e-6
        self._all_images = any(p and n < 2.0 * self._cut_cl + 1.0
                               for p, n in zip(geo.periodic, (geo.nx, geo.ny, geo.nz)))
        # thread-private boxes of the per-sphere setup
        nthr = numba.config.NUMBA_NUM_THREADS
        B3 = self._B ** 3
        self._scratch8 = np.zeros((nthr, 8 * B3 + (self._B + 1) ** 3))
        self._scratch_rows = np.zeros((nthr, 2 * self._B ** 2), dtype=np.int64)
        self._field = None  # dense (3, N) force field (allocated on use)
        self._fm_flip = False  # which of the two marker-force buffers the next step writes
        self.n_clusters = 0
        self._runs = None  # x-runs of the nodes forced in the last call (row, x0, len)
        self._row_first = None  # the runs of each row (row_first[r]..row_first[r + 1] - 1)
        self._centres = np.zeros((0, 3))
        self.P_inner = self.L_inner = None
        self.v_end = self.omega_end = None
        self.timing = None

    @property
    def settings(self):
        """The settings a calibration table must match."""
        return dict(kernel=self.kernel, n_iter=self.n_iter, retraction=self.retraction,
                    warm_start=self.warm_start)

    @property
    def force(self):
        """The (3, N) force field of the current step for ``Fluid.step``, or None if empty."""
        return self._field if self._runs is not None else None

    @property
    def forced_runs(self):
        """The x-runs of the nodes where ``force`` may be non-zero, per row, for
        ``Fluid.step(force, runs)``: ``(row_first, x0, length)`` (see there), or None if empty."""
        if self._runs is None:
            return None
        return self._row_first, self._runs[1], self._runs[2]

    @property
    def X(self):
        """Marker positions (M, 3) of the last call."""
        return self.markers(self._centres)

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

    def _work(self, name, n, tail=(), dtype=np.float64):
        """A work array of n rows kept between steps (a view of a buffer that only grows;
        contents undefined)."""
        b = self._buf.get(name)
        if b is None or b.shape[0] < n or b.shape[1:] != tuple(tail) or b.dtype != dtype:
            cap = max(n, int(1.25 * b.shape[0]) if b is not None and b.shape[1:] == tuple(tail) else n)
            b = self._buf[name] = np.empty((cap,) + tuple(tail), dtype=dtype)
        return b[:n]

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
               Iw, Iinv, np.ascontiguousarray(va), wa, np.ascontiguousarray(agg.first, dtype=np.int64))
        c = np.ascontiguousarray(agg.r, dtype=np.float64)
        return self._compute(c, _E2, _E2, rig)

    # -- the work ---------------------------------------------------------------------------------
    def _tick(self, name, t0):
        t = time.perf_counter()
        if self.timing is not None:
            self.timing[name] = self.timing.get(name, 0.0) + t - t0
        return t

    #: below this many markers a step runs on one thread (the parallel regions would cost more
    #: than they save)
    SERIAL_MARKERS = 4096

    def _compute(self, c, v, w, rig):
        nthr = numba.get_num_threads()
        if nthr > 1 and c.shape[0] * self.n_markers < self.SERIAL_MARKERS:
            numba.set_num_threads(1)
            try:
                return self._compute_on(c, v, w, rig)
            finally:
                numba.set_num_threads(nthr)
        return self._compute_on(c, v, w, rig)

    def _compute_on(self, c, v, w, rig):
        fl = self.fluid
        if self._runs is not None:
            self.clear()
        nsph = c.shape[0]
        self._centres = c
        if nsph == 0:
            z = np.zeros((0, 3))
            self.F_ibm, self.T_ibm, self.F_inner, self.T_inner = z, z.copy(), z.copy(), z.copy()
            self.Fm = np.zeros((0, 3))
            self.slip = np.zeros(0)
            self.P_inner = self.L_inner = None
            self._Fm_prev = None
            if rig is not None:
                self.v_end, self.omega_end = rig[5], rig[6]
            return z.copy(), z.copy()
        t0 = time.perf_counter()
        fl.prepare()
        N = fl.N
        NZ, NY, NX = fl.shape
        geo = fl.geometry
        nx = geo.nx
        per_x = bool(geo.periodic[0])
        if self._field is None:
            self._field = np.zeros((3, N), dtype=fl.dtype)
        B = self._B
        NL = self.n_markers
        M = nsph * NL
        kid = self.kid
        lattice_inner = self.inner == "lattice"
        implicit = rig is not None
        g = np.ascontiguousarray(fl.body_force, dtype=np.float64)
        if implicit:
            sph_agg, arm, mass, Iw, Iinv, va, wa, agg_first = rig
        else:
            sph_agg, arm, mass, Iw, Iinv, va, wa, agg_first = _EI, _E2, _E1, _E3, _E3, _E2, _E2, _EI
        # 1. clusters of spheres that share no stencil node with the others
        while True:
            cap = self._buf["pi"].shape[0] if "pi" in self._buf else 64 * nsph
            pi = self._work("pi", cap, (), np.int64)
            pj = self._work("pj", cap, (), np.int64)
            ps = self._work("ps", cap, (3,), np.int64)
            npair = pair_list(c, self._cut_cl, self._dims, self._per, self._all_images, pi, pj, ps)
            if npair >= 0:
                break
            self._work("pi", 2 * (-npair), (), np.int64)
        cl_of = self._work("cl_of", nsph, (), np.int64)
        cl_first = self._work("cl_first", nsph + 1, (), np.int64)
        cl_sph = self._work("cl_sph", nsph, (), np.int64)
        nb_first = self._work("nb_first", nsph + 1, (), np.int64)
        nb_list = self._work("nb_list", max(npair, 1), (), np.int64)
        nb_shift = self._work("nb_shift", max(npair, 1), (3,), np.int64)
        ncl = _clusters(nsph, npair, pi, pj, ps, c, self._cut_nb if lattice_inner else -1.0, sph_agg, mass.size,
                        implicit, cl_of, cl_first, cl_sph, nb_first, nb_list, nb_shift)
        # the clusters, largest first, for the work queue of the forcing
        cl_order = np.argsort(-np.diff(cl_first[:ncl + 1]), kind="stable")
        t0 = self._tick("clusters", t0)
        # 2. footprints, x-runs (slots numbered cluster by cluster), box -> slot maps
        o = self._work("o", nsph, (3,), np.int64)
        row_id = self._work("row_id", nsph, (B, B), np.int64)
        xa = self._work("xa", nsph, (B, B), np.int64)
        xb = self._work("xb", nsph, (B, B), np.int64)
        _footprints(c, self._ext, self.r_marker, self._hw, self._R_in, B, self._dims, self._per, NY,
                    o, row_id, xa, xb)
        nrows = NZ * NY
        cap = nsph * B * B
        cnt = self._work("cnt", nrows + 1, (), np.int64)
        ent_s = self._work("ent_s", cap, (), np.int64)
        ent_l = self._work("ent_l", cap, (), np.int64)
        ent_c = self._work("ent_c", cap, (), np.int64)
        run_row = self._work("run_row", cap, (), np.int64)
        run_x0 = self._work("run_x0", cap, (), np.int64)
        run_len = self._work("run_len", cap, (), np.int64)
        run_base = self._work("run_base", cap, (), np.int64)
        run_cl = self._work("run_cl", cap, (), np.int64)
        row_first = self._work("row_first", nrows + 1, (), np.int64)
        nr, K = _merge_runs(row_id, xa, xb, o, nx, per_x, nrows, cl_of, ncl, cnt, ent_s, ent_l, ent_c,
                            run_row, run_x0, run_len, run_base, run_cl, row_first)
        runs = (run_row[:nr], run_x0[:nr], run_len[:nr], run_base[:nr])
        Tbox = self._work("Tbox", nsph, (B * B * B,), np.int32)
        _fill_boxes(row_id, xa, xb, o, nx, per_x, runs[1], runs[2], runs[3], row_first, K, Tbox)
        t0 = self._tick("runs", t0)
        # 3. moments on the runs, node velocities
        G = self._work("G", K + 1, (4,))
        U = self._work("U", K + 1, (4,))
        fl.moments_on_runs(runs[0], runs[1], runs[2], runs[3], G)
        _node_state(*runs, NX, nx, per_x, self._solid, g, K, G, U)
        t0 = self._tick("moments", t0)
        # 4. the forcing, cluster by cluster
        S1 = self.S1
        W = self._work("W", M, (3 * S1,))
        T0 = self._work("T0", M, (), np.int64)
        mnorm = self._work("mnorm", M)
        rm = self._work("rm", M)
        gam = self._work("gam", M, (4,))
        beta = self._work("beta", M)
        e = self._work("e", M, (3,))
        dFm = self._work("dFm", M, (3,))
        self._fm_flip = not self._fm_flip  # two buffers: this step's and the last
        Fm = self._work("Fm_a" if self._fm_flip else "Fm_b", M, (3,))
        slip = self._work("slip_a" if self._fm_flip else "slip_b", M)
        P0 = np.zeros((nsph, 3))
        L0 = np.zeros((nsph, 3))
        vol = np.zeros(nsph)
        x_first = np.zeros(nsph + 1, dtype=np.int64)
        cand = self._work("cand", max(int(nb_first[nsph]) * NL, 1) if lattice_inner else 1, (), np.int64)
        if lattice_inner:
            _count_cross(c, self.offsets, nb_first, nb_list, nb_shift, self._hw, self._R_in + 1e-6, x_first, cand)
            np.cumsum(x_first, out=x_first)
        nx_ = int(x_first[-1])
        x_m = self._work("x_m", max(nx_, 1), (), np.int64)
        x_g = self._work("x_g", max(nx_, 1), (4,))
        have_prev = lattice_inner and self.P_inner is not None and self.P_inner.shape == (nsph, 3)
        Pp = self.P_inner if have_prev else P0
        Lp = self.L_inner if have_prev else L0
        warm = self.warm_start and self._Fm_prev is not None and self._Fm_prev.shape == (M, 3)
        NA = mass.size
        F = np.zeros((nsph, 3))
        T = np.zeros((nsph, 3))
        Fibm = np.zeros((nsph, 3))
        Tibm = np.zeros((nsph, 3))
        Fin = np.zeros((nsph, 3))
        Tin = np.zeros((nsph, 3))
        esum = np.zeros((nsph, 6))
        csum = np.zeros((nsph, 10))
        sums = np.zeros((nsph, 12))
        A0 = np.zeros((NA, 6, 6))
        xs = np.zeros((NA, 6))
        t0 = self._tick("setup", t0)
        _forcing(max(1, numba.get_num_threads()), cl_order, np.zeros(1, dtype=np.int64), cl_first, cl_sph, c,
                 self.offsets, o, B, Tbox, xa, xb, G, U, g, self.a_input, lattice_inner, kid, self._scratch8,
                 self._scratch_rows,
                 nb_first, nb_list, nb_shift, cand, x_first, x_m, x_g,
                 W, T0, mnorm, rm, gam, beta, P0, L0, vol, Pp, Lp, have_prev, implicit, sph_agg, agg_first, arm,
                 mass, Iw, Iinv, va, wa, v, w, warm, self._Fm_prev if warm else Fm, Fm, dFm, e, slip,
                 self.measure_slip, self.n_iter, self.dV, esum, csum, sums, A0, xs, F, T, Fibm, Tibm, Fin, Tin)
        t0 = self._tick("forcing", t0)
        # 5. the node force, loads and inner momenta after forcing (for the next step)
        _scatter_runs(*runs, NX, nx, per_x, N, self._solid, g, G, U, self._field.reshape(-1))
        self._runs = runs
        self._row_first = row_first
        self._Fm_prev = Fm if self.warm_start else None
        self.F_ibm, self.T_ibm = Fibm, Tibm
        self.F_inner = F - Fibm
        self.T_inner = T - Tibm
        if lattice_inner:
            self.P_inner, self.L_inner = P0 + Fin, L0 + Tin
            self.inner_volume = vol
        self.Fm, self.slip = Fm, slip
        if implicit:
            self.v_end, self.omega_end = va, wa
            self.L_end = np.einsum("aij,aj->ai", Iw, wa)
        self.n_clusters = ncl
        self._tick("finish", t0)
        return F, T

    def clear(self):
        """Zero the force field at the nodes forced in the last call (call after the step)."""
        if self._runs is not None:
            geo = self.fluid.geometry
            nthr = numba.get_num_threads()
            serial = nthr > 1 and self._centres.shape[0] * self.n_markers < self.SERIAL_MARKERS
            if serial:
                numba.set_num_threads(1)
            try:
                _clear_runs(*self._runs[:3], self.fluid.shape[2], geo.nx, bool(geo.periodic[0]), self.fluid.N,
                            self._field.reshape(-1))
            finally:
                if serial:
                    numba.set_num_threads(nthr)
            self._runs = None
