"""The immersed boundaries resident on the GPU: ``DeviceIBM``, the multi-direct forcing of
``solver.ibm.ibm.IBM`` (same settings, same equations, same outputs) with every array of the step
on the device of a ``DeviceFluid``.

Traffic per step: up, the sphere states (centres and box origins, and either the prescribed
velocities or, for the implicit coupling, the agglomerates' mass, inertia, end-of-step velocity
guesses, arms and the sphere order: about 13 values per sphere and 27 per agglomerate); down, the
loads and their parts, the end-of-step velocities and the inner-fluid momenta (about 33 values
per sphere). The moments, the node velocities, the inner fractions, the stencils, the marker
forces and the node force never leave the device; the node force is written into the fluid's own
force field (:class:`solver.cuda.fluid.ResidentForce`) and cleared after the fluid step.

Layout. Per node, dense device arrays indexed by the flat padded node n (the fluid's layout) plus
a dummy entry N that stays zero (nodes outside the fluid interior map to it, as to the CPU's dummy
slot): ``G`` = (jx, jy, jz, rho), ``U`` = (ux, uy, uz, h = 1/(2 rho)), ``A`` = sum_i alpha_i.
Per sphere a box of B^3 nodes with the CPU's origin ``o`` and ``node_of[i, t]`` the node of box
position t (the CPU's ``Tbox`` with nodes for slots); only the box nodes are ever read or written.

Threads. One per box node (moments and node state, node force, clearing), one per marker
(stencils, interpolation, force increments, spreading), a block per sphere for the sums over its
markers or its box rows (inner fractions and their momentum, the node force on the inner cells;
each thread a strided share, then a fixed-order tree reduction in shared memory,
:func:`_block_reduce`) and one thread per unit (an agglomerate with implicit coupling, a sphere
otherwise: the loads and the pushes on the end-of-step velocities, in sphere order) or per
agglomerate (the 6x6 solve). The host sends one buffer of floats and one of integers per step
and reads one buffer back. The arithmetic of each stage is the CPU's (the helpers that hold it,
``bodies.push_arrays``, ``assemble_matrix``, ``body_rhs``, ``solve6``, ``add_force_moment``,
``add_solve_terms``, ``marker_increment``, ``setup.cell_fraction``, ``delta.roma_weights``, ``delta.phi``, ``footprints.padded_index``, are the CPU
functions compiled for the device); what differs is the order of some sums: the spreading adds
into the nodes with atomics (the order in which a node shared by several markers receives them is
the scheduler's) and the per-sphere sums run as tree reductions. The difference to the CPU path
is round-off: at most 1e-10 of the largest value after a few coupled steps in float64 (measured
6.9e-15, tests/cuda/test_device_ibm.py); the CPU path stays bitwise deterministic.
"""
import math

import numpy as np
from numba import cuda

from . import kernels as fluid_kernels
from .fluid import RESIDENT, SIMULATED, DeviceFluid, _blocks, _launch, _threads
from .. import cuda as backend
from ..ibm import bodies, delta, footprints, setup
from ..ibm.ibm import IBM
from ..ibm.settings import HALF_DIAG

#: threads per block (the simulator runs each thread of a block; a real device is not sensitive
#: to it at these sizes)
THREADS = 64
#: threads of a block that sums over one sphere's markers or box rows (a power of two)
RT = 128

padded_index = cuda.jit(device=True)(footprints.padded_index.py_func)
roma_weights = cuda.jit(device=True)(delta.roma_weights.py_func)
phi = cuda.jit(device=True)(delta.phi.py_func)
add_force_moment = cuda.jit(device=True)(bodies.add_force_moment.py_func)
add_solve_terms = cuda.jit(device=True)(bodies.add_solve_terms.py_func)
marker_increment = cuda.jit(device=True)(bodies.marker_increment.py_func)
cell_fraction = cuda.jit(device=True)(setup.cell_fraction.py_func)
push_arrays = cuda.jit(device=True)(bodies.push_arrays.py_func)
assemble_matrix = cuda.jit(device=True)(bodies.assemble_matrix.py_func)
body_rhs = cuda.jit(device=True)(bodies.body_rhs.py_func)
solve6 = cuda.jit(device=True)(bodies.solve6.py_func)
node_moments = fluid_kernels.node_moments


def _grid(n, rows=1):
    """(blocks, threads) of a launch over n items per row and ``rows`` rows (blockIdx.y; one
    thread per row on the simulator, ``solver.cuda.fluid.SIMULATED``: the kernels stride)."""
    t = _threads(n, THREADS)
    return (_blocks(n, t), rows), t


#: threads of the launches with a block per sphere (a power of two, at most RT; one on the
#: simulator, where tests/cuda/test_device_ibm.py also runs them with a few)
REDUCE_THREADS = 1 if SIMULATED else RT


def _per_sphere(nsph):
    """(blocks, threads) of a launch with a block per sphere (:func:`_block_reduce`)."""
    return nsph, REDUCE_THREADS


def _grid1(n):
    """(blocks, threads) of a one-dimensional launch over n items."""
    return _launch(n, THREADS)


# -- stencils -----------------------------------------------------------------------------------
@cuda.jit(device=True)
def _weights(x, kid, w):
    """1-D weights of a point at x along one axis into ``w``; the padded index of the first
    stencil node (``delta.axis_weights``)."""
    if kid == 0:
        p, w0, w1, w2 = roma_weights(x)
        w[0] = w0
        w[1] = w1
        w[2] = w2
        return p
    base = int(math.floor(x + 0.5)) - 1
    for s in range(4):
        w[s] = phi((base + s - 0.5) - x, kid)
    return base


@cuda.jit(device=True)
def _marker_target(i, ox, oy, oz, implicit, v, w, sph_agg, arm, va, wa):
    """The velocity the marker at offset (ox, oy, oz) of sphere i is driven to (``forcing._target``)."""
    if implicit:
        a = sph_agg[i]
        W0, W1, W2 = wa[a, 0], wa[a, 1], wa[a, 2]
        V0 = va[a, 0] + W1 * arm[i, 2] - W2 * arm[i, 1]
        V1 = va[a, 1] + W2 * arm[i, 0] - W0 * arm[i, 2]
        V2 = va[a, 2] + W0 * arm[i, 1] - W1 * arm[i, 0]
    else:
        W0, W1, W2 = w[i, 0], w[i, 1], w[i, 2]
        V0, V1, V2 = v[i, 0], v[i, 1], v[i, 2]
    return V0 + W1 * oz - W2 * oy, V1 + W2 * ox - W0 * oz, V2 + W0 * oy - W1 * ox


# -- kernels ------------------------------------------------------------------------------------
@cuda.jit
def box_nodes(o, B, dims, per, NY, NX, N, f, src_off, wrap, c64, solid, g, node_of, G, U, A, rows):
    """Per box node (x: position t in sphere blockIdx.y's box): its node (``node_of``; N outside
    the interior), the moments and Guo velocity there (``footprints.node_state``: zeros at solid
    nodes), A = 0, and its row flagged for the force of the fluid step."""
    i = cuda.blockIdx.y
    for t in range(cuda.blockIdx.x * cuda.blockDim.x + cuda.threadIdx.x, B * B * B, cuda.gridDim.x * cuda.blockDim.x):
        _box_nodes(i, t, o, B, dims, per, NY, NX, N, f, src_off, wrap, c64, solid, g, node_of, G, U, A, rows)


@cuda.jit(device=True)
def _box_nodes(i, t, o, B, dims, per, NY, NX, N, f, src_off, wrap, c64, solid, g, node_of, G, U, A, rows):
    dz = t // (B * B)
    dy = (t // B) % B
    dx = t % B
    pz, okz = padded_index(o[i, 2] + dz, dims[2], per[2])
    py, oky = padded_index(o[i, 1] + dy, dims[1], per[1])
    px, okx = padded_index(o[i, 0] + dx, dims[0], per[0])
    if not (okz and oky and okx):
        node_of[i, t] = N
        return
    row = pz * NY + py
    n = row * NX + px
    node_of[i, t] = n
    rows[row] = 1
    A[n] = 0.0
    if solid[n]:
        for k in range(4):
            G[n, k] = 0.0
            U[n, k] = 0.0
        return
    r, jx, jy, jz = node_moments(f, src_off, n, c64, NX, wrap)
    G[n, 0] = jx
    G[n, 1] = jy
    G[n, 2] = jz
    G[n, 3] = r
    inv = 1.0 / r
    U[n, 0] = (jx + 0.5 * g[0]) * inv
    U[n, 1] = (jy + 0.5 * g[1]) * inv
    U[n, 2] = (jz + 0.5 * g[2]) * inv
    U[n, 3] = 0.5 * inv


@cuda.jit
def inner_cells(c, o, B, R, node_of, G, g, alpha, A, P0, L0, vol, count):
    """Per sphere (a block; its threads take the box rows): the cells with a non-zero inner
    fraction (``setup.inner_cells``, level set at the 8 corners of each cell, Kempe & Froehlich),
    their fractions into ``alpha`` (i, box position) and onto ``A`` (atomics), and the sphere's
    inner momentum before forcing (sum alpha m, sum alpha (x - c) x m, m = j + g), inner volume
    and cell count, summed over the rows by :func:`_block_reduce`."""
    i = cuda.blockIdx.x
    acc = cuda.local.array(8, np.float64)
    for k in range(8):
        acc[k] = 0.0
    for r in range(cuda.threadIdx.x, B * B, cuda.blockDim.x):
        row = _inner_row(i, r, c, o, B, R, node_of, G, g, alpha, A)
        for k in range(8):
            acc[k] += row[k]
    sh = cuda.shared.array((RT, 16), np.float64)
    _block_reduce(sh, acc, 8)
    if cuda.threadIdx.x == 0:
        for k in range(3):
            P0[i, k] = sh[0, k]
            L0[i, k] = sh[0, 3 + k]
        vol[i] = sh[0, 6]
        count[i] = sh[0, 7]


@cuda.jit(device=True)
def _inner_row(i, r, c, o, B, R, node_of, G, g, alpha, A):
    """Row r of sphere i's box: its inner fractions (into ``alpha`` and ``A``) and the row's
    (sum alpha m, sum alpha (x - c) x m, sum alpha, count), an 8-tuple."""
    dz = r // B
    dy = r % B
    cx, cy, cz = c[i, 0], c[i, 1], c[i, 2]
    ox, oy, oz = o[i, 0], o[i, 1], o[i, 2]
    Ro = R + HALF_DIAG
    Ri = R - HALF_DIAG
    t = r * B
    for dx in range(B):
        alpha[i, t + dx] = 0.0
    acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    v = 0.0
    cnt = 0
    Dz = oz + dz - 0.5 - cz
    Dy = oy + dy - 0.5 - cy
    q2 = Ro * Ro - Dy * Dy - Dz * Dz
    if q2 > 0.0:
        w = math.sqrt(q2) + 1.0
        lo = max(0, int(math.floor(cx + 0.5 - ox - w)))
        hi = min(B - 1, int(math.ceil(cx + 0.5 - ox + w)))
        for dx in range(lo, hi + 1):
            n = node_of[i, t + dx]
            if G[n, 3] == 0.0:
                continue
            Dx = ox + dx - 0.5 - cx
            d2 = Dx * Dx + Dy * Dy + Dz * Dz
            a = cell_fraction(ox + dx - 1, oy + dy - 1, oz + dz - 1, cx, cy, cz, d2, R, Ri, Ro)
            if a != 0.0:
                acc = add_force_moment(acc, (1.0, Dx, Dy, Dz), a * (G[n, 0] + g[0]), a * (G[n, 1] + g[1]),
                                       a * (G[n, 2] + g[2]))
                v += a
                cnt += 1
                alpha[i, t + dx] = a
                cuda.atomic.add(A, n, a)
    return acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], v, float(cnt)


@cuda.jit(device=True)
def _block_reduce(sh, vals, nv):
    """Sum the ``nv`` values ``vals`` of every thread of the block into ``sh[0, :nv]`` (``sh``
    (RT, >= nv) shared), in a fixed tree order (blockDim.x a power of two): the same sums at every
    launch."""
    t = cuda.threadIdx.x
    for k in range(nv):
        sh[t, k] = vals[k]
    cuda.syncthreads()
    s = cuda.blockDim.x // 2
    while s > 0:
        if t < s:
            for k in range(nv):
                sh[t, k] += sh[t + s, k]
        cuda.syncthreads()
        s //= 2


@cuda.jit
def marker_stencils(c, o, B, kid, offs, node_of, G, A, zero_fm, W, T0, mnorm, rm, beta, Fm):
    """Per marker: its stencil (``setup.marker_stencils``: 1-D weights, box-local origin, norm
    over the fluid nodes folded into the z weights), interpolated density and the share of a
    spread force outside every sphere's inner cells; ``zero_fm``: zero its force (no warm
    start)."""
    for m in range(cuda.grid(1), W.shape[0], cuda.gridsize(1)):
        _marker_stencils(m, c, o, B, kid, offs, node_of, G, A, zero_fm, W, T0, mnorm, rm, beta, Fm)


@cuda.jit(device=True)
def _marker_stencils(m, c, o, B, kid, offs, node_of, G, A, zero_fm, W, T0, mnorm, rm, beta, Fm):
    NL = offs.shape[0]
    i = m // NL
    j = m - i * NL
    S1 = 3 if kid == 0 else 4
    wx = cuda.local.array(4, np.float64)
    wy = cuda.local.array(4, np.float64)
    wz = cuda.local.array(4, np.float64)
    bx = _weights(c[i, 0] + offs[j, 0], kid, wx) - o[i, 0]
    by = _weights(c[i, 1] + offs[j, 1], kid, wy) - o[i, 1]
    bz = _weights(c[i, 2] + offs[j, 2], kid, wz) - o[i, 2]
    t0 = (bz * B + by) * B + bx
    s_rho = 0.0
    s_fl = 0.0
    s_a = 0.0
    for cc in range(S1):
        for bb in range(S1):
            wzy = wz[cc] * wy[bb]
            row = t0 + (cc * B + bb) * B
            for a in range(S1):
                n = node_of[i, row + a]
                w = wzy * wx[a]
                rho = G[n, 3]
                s_rho += w * rho
                if rho != 0.0:
                    s_fl += w
                s_a += w * A[n]
    nm = 1.0 / s_fl if s_fl > 0.0 else 0.0
    mnorm[m] = nm
    rm[m] = nm * s_rho
    T0[m] = t0
    for a in range(S1):
        W[m, a] = wx[a]
        W[m, S1 + a] = wy[a]
        W[m, 2 * S1 + a] = nm * wz[a]
    beta[m] = 1.0 - nm * s_a
    if zero_fm:
        Fm[m, 0] = 0.0
        Fm[m, 1] = 0.0
        Fm[m, 2] = 0.0


@cuda.jit
def start_loads(unit_first, unit_sph, prev, implicit, P0, L0, Pp, Lp, LD, sph_agg, arm, mass, Iinv, va, wa):
    """Per unit, sphere by sphere (``forcing._start_loads``): the loads before the passes (the
    explicit part of the inner-fluid correction, P0 - P_prev) and their push on the body."""
    for u in range(cuda.grid(1), unit_first.size - 1, cuda.gridsize(1)):
        _start_loads(u, unit_first, unit_sph, prev, implicit, P0, L0, Pp, Lp, LD, sph_agg, arm, mass, Iinv, va, wa)


@cuda.jit(device=True)
def _start_loads(u, unit_first, unit_sph, prev, implicit, P0, L0, Pp, Lp, LD, sph_agg, arm, mass, Iinv, va, wa):
    for s in range(unit_first[u], unit_first[u + 1]):
        i = unit_sph[s]
        for k in range(3):
            LD[0, i, k] = P0[i, k] - Pp[i, k] if prev else 0.0
            LD[1, i, k] = L0[i, k] - Lp[i, k] if prev else 0.0
            for q in range(2, 6):
                LD[q, i, k] = 0.0
        if implicit:
            push_arrays(sph_agg[i], arm[i, 0], arm[i, 1], arm[i, 2], mass, Iinv, va, wa, LD[0, i, 0], LD[0, i, 1],
                        LD[0, i, 2], LD[1, i, 0], LD[1, i, 1], LD[1, i, 2])


@cuda.jit
def interpolate(B, kid, offs, node_of, U, W, T0, implicit, v, w, sph_agg, arm, va, wa, want_slip, e, slip):
    """Per marker (``forcing.interp_sphere``): U_m = sum W u over its stencil, the slip
    e = U_d - U_m and its size."""
    for m in range(cuda.grid(1), e.shape[0], cuda.gridsize(1)):
        _interpolate(m, B, kid, offs, node_of, U, W, T0, implicit, v, w, sph_agg, arm, va, wa, want_slip, e, slip)


@cuda.jit(device=True)
def _interpolate(m, B, kid, offs, node_of, U, W, T0, implicit, v, w, sph_agg, arm, va, wa, want_slip, e, slip):
    NL = offs.shape[0]
    i = m // NL
    j = m - i * NL
    S1 = 3 if kid == 0 else 4
    t0 = T0[m]
    u0 = 0.0
    u1 = 0.0
    u2 = 0.0
    for cc in range(S1):
        for bb in range(S1):
            wzy = W[m, 2 * S1 + cc] * W[m, S1 + bb]
            row = t0 + (cc * B + bb) * B
            for a in range(S1):
                n = node_of[i, row + a]
                wt = wzy * W[m, a]
                u0 += wt * U[n, 0]
                u1 += wt * U[n, 1]
                u2 += wt * U[n, 2]
    ox, oy, oz = offs[j, 0], offs[j, 1], offs[j, 2]
    d0, d1, d2 = _marker_target(i, ox, oy, oz, implicit, v, w, sph_agg, arm, va, wa)
    ex = d0 - u0
    ey = d1 - u1
    ez = d2 - u2
    e[m, 0] = ex
    e[m, 1] = ey
    e[m, 2] = ez
    if want_slip:
        slip[m] = math.sqrt(ex * ex + ey * ey + ez * ez)


@cuda.jit
def solve_sums(offs, e, rm, beta, dV, first, esum, csum):
    """Per sphere (a block; its threads take its markers): the right-hand side sums of the body
    solve and, on the ``first`` pass, its matrix sums (``forcing.interp_sphere``)."""
    i = cuda.blockIdx.x
    NL = offs.shape[0]
    es = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    cs = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for j in range(cuda.threadIdx.x, NL, cuda.blockDim.x):
        m = i * NL + j
        es, cs = add_solve_terms(es, cs, 2.0 * rm[m] * beta[m] * dV, offs[j, 0], offs[j, 1], offs[j, 2], e[m, 0],
                                 e[m, 1], e[m, 2], first)
    acc = cuda.local.array(16, np.float64)
    for k in range(6):
        acc[k] = es[k]
    for k in range(10):
        acc[6 + k] = cs[k]
    sh = cuda.shared.array((RT, 16), np.float64)
    _block_reduce(sh, acc, 16 if first else 6)
    if cuda.threadIdx.x == 0:
        for k in range(6):
            esum[i, k] = sh[0, k]
        if first:
            for k in range(10):
                csum[i, k] = sh[0, 6 + k]


@cuda.jit
def solve_bodies(it, first, order, arm, mass, Iw, A0, csum, esum, xs):
    """Per agglomerate: its 6x6 matrix on the first pass (``bodies.assemble_matrix``) and the
    body's response to this pass's slip (``bodies.solve_body``)."""
    for a in range(cuda.grid(1), mass.size, cuda.gridsize(1)):
        _solve_bodies(a, it, first, order, arm, mass, Iw, A0, csum, esum, xs)


@cuda.jit(device=True)
def _solve_bodies(a, it, first, order, arm, mass, Iw, A0, csum, esum, xs):
    if it == 0:
        assemble_matrix(a, first, order, arm, mass, Iw, A0, csum)
    bb = cuda.local.array(6, np.float64)
    M = cuda.local.array((6, 6), np.float64)
    for p in range(6):
        bb[p] = 0.0
        for q in range(6):
            M[p, q] = A0[a, p, q]
    body_rhs(a, first, order, arm, esum, bb)
    solve6(M, bb, xs[a])


@cuda.jit
def marker_forces(offs, warm, implicit, rm, e, sph_agg, arm, xs, Fm0, Fm, dFm):
    """Per marker (``forcing.marker_forces``): this pass's force increment (the warm start: the
    previous step's force), added to its force."""
    for m in range(cuda.grid(1), Fm.shape[0], cuda.gridsize(1)):
        _marker_forces(m, offs, warm, implicit, rm, e, sph_agg, arm, xs, Fm0, Fm, dFm)


@cuda.jit(device=True)
def _marker_forces(m, offs, warm, implicit, rm, e, sph_agg, arm, xs, Fm0, Fm, dFm):
    NL = offs.shape[0]
    if warm:
        fx, fy, fz = Fm0[m, 0], Fm0[m, 1], Fm0[m, 2]
        Fm[m, 0] = fx
        Fm[m, 1] = fy
        Fm[m, 2] = fz
    else:
        i = m // NL
        j = m - i * NL
        X = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        ax = ay = az = 0.0
        if implicit:
            a = sph_agg[i]
            X = (xs[a, 0], xs[a, 1], xs[a, 2], xs[a, 3], xs[a, 4], xs[a, 5])
            ax, ay, az = arm[i, 0], arm[i, 1], arm[i, 2]
        fx, fy, fz = marker_increment(2.0 * rm[m], e[m, 0], e[m, 1], e[m, 2], X, ax + offs[j, 0], ay + offs[j, 1],
                                      az + offs[j, 2])
        Fm[m, 0] += fx
        Fm[m, 1] += fy
        Fm[m, 2] += fz
    dFm[m, 0] = fx
    dFm[m, 1] = fy
    dFm[m, 2] = fz


@cuda.jit
def force_sums(offs, dFm, sums):
    """Per sphere (a block; its threads take its markers): (sum dF, sum off x dF) of this pass."""
    i = cuda.blockIdx.x
    NL = offs.shape[0]
    own = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for j in range(cuda.threadIdx.x, NL, cuda.blockDim.x):
        m = i * NL + j
        own = add_force_moment(own, (1.0, offs[j, 0], offs[j, 1], offs[j, 2]), dFm[m, 0], dFm[m, 1], dFm[m, 2])
    acc = cuda.local.array(6, np.float64)
    for k in range(6):
        acc[k] = own[k]
    sh = cuda.shared.array((RT, 16), np.float64)
    _block_reduce(sh, acc, 6)
    if cuda.threadIdx.x == 0:
        for k in range(6):
            sums[i, k] = sh[0, k]


@cuda.jit
def spread(B, kid, NL, N, node_of, W, T0, dV, dFm, U):
    """Per marker (``forcing.spread_owned``): U += w h dF dV at its stencil nodes (atomics)."""
    for m in range(cuda.grid(1), dFm.shape[0], cuda.gridsize(1)):
        _spread(m, B, kid, NL, N, node_of, W, T0, dV, dFm, U)


@cuda.jit(device=True)
def _spread(m, B, kid, NL, N, node_of, W, T0, dV, dFm, U):
    i = m // NL
    S1 = 3 if kid == 0 else 4
    t0 = T0[m]
    f0 = dV * dFm[m, 0]
    f1 = dV * dFm[m, 1]
    f2 = dV * dFm[m, 2]
    for cc in range(S1):
        for bb in range(S1):
            wzy = W[m, 2 * S1 + cc] * W[m, S1 + bb]
            row = t0 + (cc * B + bb) * B
            for a in range(S1):
                n = node_of[i, row + a]
                if n == N:
                    continue
                s = wzy * W[m, a] * U[n, 3]
                cuda.atomic.add(U, (n, 0), s * f0)
                cuda.atomic.add(U, (n, 1), s * f1)
                cuda.atomic.add(U, (n, 2), s * f2)


@cuda.jit
def inner_share(c, o, B, node_of, alpha, G, U, g, now):
    """Per sphere (a block; its threads take the box rows; ``bodies.inner_share``): the node force
    F = 2 rho (u - u0) of the spreading so far on its inner cells, (sum alpha F, sum alpha (x - c)
    x F), into ``now[i]``."""
    i = cuda.blockIdx.x
    acc = cuda.local.array(6, np.float64)
    for k in range(6):
        acc[k] = 0.0
    for r in range(cuda.threadIdx.x, B * B, cuda.blockDim.x):
        row = _share_row(i, r, c, o, B, node_of, alpha, G, U, g)
        for k in range(6):
            acc[k] += row[k]
    sh = cuda.shared.array((RT, 16), np.float64)
    _block_reduce(sh, acc, 6)
    if cuda.threadIdx.x == 0:
        for k in range(6):
            now[i, k] = sh[0, k]


@cuda.jit(device=True)
def _share_row(i, r, c, o, B, node_of, alpha, G, U, g):
    """Row r of sphere i's box: (sum alpha F, sum alpha (x - c) x F) over its inner cells."""
    dz = r // B
    dy = r % B
    hx, hy, hz = 0.5 * g[0], 0.5 * g[1], 0.5 * g[2]
    sx, sy, sz = o[i, 0] - 0.5 - c[i, 0], o[i, 1] - 0.5 - c[i, 1], o[i, 2] - 0.5 - c[i, 2]
    acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    t = r * B
    for dx in range(B):
        a = alpha[i, t + dx]
        if a == 0.0:
            continue
        n = node_of[i, t + dx]
        inv = 2.0 * U[n, 3]
        f2 = 2.0 * G[n, 3]
        fx = f2 * (U[n, 0] - (G[n, 0] + hx) * inv)
        fy = f2 * (U[n, 1] - (G[n, 1] + hy) * inv)
        fz = f2 * (U[n, 2] - (G[n, 2] + hz) * inv)
        acc = add_force_moment(acc, (a, a * (dx + sx), a * (dy + sy), a * (dz + sz)), fx, fy, fz)
    return acc


@cuda.jit
def apply_loads(unit_first, unit_sph, inner, implicit, now, share, sums, dV, LD, sph_agg, arm, mass, Iinv, va, wa):
    """Per unit, sphere by sphere (``bodies.apply_loads``): the exact load increments of the
    spreading just done (minus the marker force increments, plus the change of the node force on
    the sphere's inner cells) and, for implicit coupling, their push on the body."""
    for u in range(cuda.grid(1), unit_first.size - 1, cuda.gridsize(1)):
        _apply_loads(u, unit_first, unit_sph, inner, implicit, now, share, sums, dV, LD, sph_agg, arm, mass, Iinv, va,
                     wa)


@cuda.jit(device=True)
def _apply_loads(u, unit_first, unit_sph, inner, implicit, now, share, sums, dV, LD, sph_agg, arm, mass, Iinv, va, wa):
    gg = cuda.local.array(6, np.float64)
    for s in range(unit_first[u], unit_first[u + 1]):
        i = unit_sph[s]
        for k in range(6):
            gg[k] = 0.0
        if inner:
            for k in range(6):
                gg[k] = now[i, k] - share[i, k]
                share[i, k] = now[i, k]
        d0 = gg[0] - dV * sums[i, 0]
        d1 = gg[1] - dV * sums[i, 1]
        d2 = gg[2] - dV * sums[i, 2]
        d3 = gg[3] - dV * sums[i, 3]
        d4 = gg[4] - dV * sums[i, 4]
        d5 = gg[5] - dV * sums[i, 5]
        LD[0, i, 0] += d0
        LD[0, i, 1] += d1
        LD[0, i, 2] += d2
        LD[1, i, 0] += d3
        LD[1, i, 1] += d4
        LD[1, i, 2] += d5
        for k in range(3):
            LD[2, i, k] -= dV * sums[i, k]
            LD[3, i, k] -= dV * sums[i, 3 + k]
            LD[4, i, k] += gg[k]
            LD[5, i, k] += gg[3 + k]
        if implicit:
            push_arrays(sph_agg[i], arm[i, 0], arm[i, 1], arm[i, 2], mass, Iinv, va, wa, d0, d1, d2, d3, d4, d5)


@cuda.jit
def node_force(B, N, node_of, solid, G, U, g, field):
    """Per box node (``footprints.node_force``): the node force of the step, F = 2 rho (u - u0),
    into the fluid's (3, N) force field (zero at solid nodes and where no marker reached)."""
    i = cuda.blockIdx.y
    for t in range(cuda.blockIdx.x * cuda.blockDim.x + cuda.threadIdx.x, B * B * B, cuda.gridDim.x * cuda.blockDim.x):
        _node_force(i, t, B, N, node_of, solid, G, U, g, field)


@cuda.jit(device=True)
def _node_force(i, t, B, N, node_of, solid, G, U, g, field):
    n = node_of[i, t]
    if n == N:
        return
    if solid[n]:
        field[n] = 0.0
        field[N + n] = 0.0
        field[2 * N + n] = 0.0
        return
    rho = G[n, 3]
    inv = 1.0 / rho
    f2 = 2.0 * rho
    field[n] = f2 * (U[n, 0] - (G[n, 0] + 0.5 * g[0]) * inv)
    field[N + n] = f2 * (U[n, 1] - (G[n, 1] + 0.5 * g[1]) * inv)
    field[2 * N + n] = f2 * (U[n, 2] - (G[n, 2] + 0.5 * g[2]) * inv)


@cuda.jit
def clear_boxes(B, N, NX, node_of, field, rows):
    """Per box node: zero the force field there and its row's flag (after the fluid step)."""
    i = cuda.blockIdx.y
    for t in range(cuda.blockIdx.x * cuda.blockDim.x + cuda.threadIdx.x, B * B * B, cuda.gridDim.x * cuda.blockDim.x):
        _clear_boxes(i, t, B, N, NX, node_of, field, rows)


@cuda.jit(device=True)
def _clear_boxes(i, t, B, N, NX, node_of, field, rows):
    n = node_of[i, t]
    if n == N:
        return
    field[n] = 0.0
    field[N + n] = 0.0
    field[2 * N + n] = 0.0
    rows[n // NX] = 0


# -- the object -------------------------------------------------------------------------------
class DeviceIBM(IBM):
    """``solver.ibm.ibm.IBM`` with the step on the device of a ``DeviceFluid`` (same arguments,
    settings and outputs: ``forces``, ``forces_for``, the loads and their parts, ``v_end``,
    ``omega_end``, ``L_end``, the inner momenta, ``Fm``, ``slip``, ``force``, checkpoints).
    ``node_force`` is a :class:`~solver.cuda.fluid.ResidentForce`: the node force already in the
    fluid's force field (``slot_runs`` is None); :meth:`clear` zeroes it after the fluid step."""

    def __init__(self, fluid, a_input, forcing=None, inner="lattice", measure_slip=False):
        if not isinstance(fluid, DeviceFluid):
            raise backend.BackendError("DeviceIBM needs the fluid on the device (solver.cuda.fluid.DeviceFluid)")
        super().__init__(fluid, a_input, forcing, inner, measure_slip)
        self._dev = {}
        self._host_bufs = {}
        self._offs = cuda.to_device(self.offsets)
        geo = fluid.geometry
        self._d_dims = cuda.to_device(self._dims)
        self._d_per = cuda.to_device(self._per)
        self._Fm_prev_d = None  # the previous step's marker forces (device), for the warm start
        self._live = False  # the node force of a step is in the fluid's field
        self._nsph = 0
        self._host_Fm = self._host_slip = None
        self.n_clusters = 0
        self._geo = geo

    # -- device buffers -------------------------------------------------------------------------
    def _buf_d(self, name, shape, dtype=np.float64, zero=False):
        """A device array kept between steps (re-made when its shape changes; ``zero``: zeroed
        when made)."""
        shape = tuple(int(s) for s in shape)
        b = self._dev.get(name)
        if b is None or b.shape != shape or b.dtype != np.dtype(dtype):
            b = self._dev[name] = cuda.to_device(np.zeros(shape, dtype=dtype)) if zero else \
                cuda.device_array(shape, dtype=dtype)
        return b

    # -- what the CPU path keeps on the host ----------------------------------------------------
    @property
    def node_force(self):
        """The node force of the current step, in the fluid's device field
        (:class:`~solver.cuda.fluid.ResidentForce`), or None outside a step."""
        return RESIDENT if self._live else None

    @property
    def slot_runs(self):
        return None

    @property
    def forced_runs(self):
        return None

    @property
    def force(self):
        """The node force of the current step as a host (3, N) field (a copy, for tests and
        diagnostics), or None outside a step."""
        if not self._live:
            return None
        return self.fluid._force.copy_to_host().reshape(3, -1)

    @property
    def Fm(self):
        """Marker forces per unit volume (M, 3) of the last call (a host copy)."""
        if self._host_Fm is None and self._nsph:
            self._host_Fm = self._dev["Fm_a" if self._fm_flip else "Fm_b"].copy_to_host()
        return self._host_Fm

    @Fm.setter
    def Fm(self, value):
        self._host_Fm = value

    @property
    def slip(self):
        """The marker slips (M,) of the last call (a host copy)."""
        if self._host_slip is None and self._nsph:
            self._host_slip = self._dev["slip"].copy_to_host()
        return self._host_slip

    @slip.setter
    def slip(self, value):
        self._host_slip = value

    def reset(self):
        super().reset()
        self._Fm_prev_d = None

    def get_state(self):
        st = super().get_state()
        st["Fm_prev"] = None if self._Fm_prev_d is None else self._Fm_prev_d.copy_to_host()
        return st

    def set_state(self, state):
        super().set_state(state)
        self._Fm_prev_d = None if self._Fm_prev is None else cuda.to_device(np.ascontiguousarray(self._Fm_prev))
        self._Fm_prev = None

    def clear(self):
        """End the step (after the fluid step): the node force and its row flags zeroed on the
        device."""
        if self._live:
            fl = self.fluid
            node_of = self._dev["node_of"]
            B = self._B
            clear_boxes[_grid(B ** 3, node_of.shape[0])](B, fl.N, fl.shape[2], node_of, fl._force, fl._rows)
            self._live = False
        self._runs = None

    # -- the step -------------------------------------------------------------------------------
    def _compute(self, c, v, w, rig):
        return self._compute_on(c, v, w, rig)

    def _upload(self, name, arrays, dtype):
        """``arrays`` (name -> host array) in one device buffer kept between steps, sent in one
        copy: the device views by name, and the host buffer with its layout (for :meth:`_download`)."""
        layout, off = {}, 0
        for k, x in arrays.items():
            layout[k] = (off, np.shape(x))
            off += max(1, int(np.size(x)))
        host = self._host_bufs.get(name)
        if host is None or host.size != off or host.dtype != np.dtype(dtype):
            host = self._host_bufs[name] = np.zeros(off, dtype=dtype)
        for k, x in arrays.items():
            o, shape = layout[k]
            host[o:o + int(np.size(x))] = np.ravel(x)
        d = self._buf_d(name, (off,), dtype)
        d.copy_to_device(host)
        views = {k: d[o:o + max(1, int(np.prod(shape)))].reshape(shape if np.prod(shape) else (1,))
                 for k, (o, shape) in layout.items()}
        return views, (host, layout)

    def _download(self, name, packed):
        """The device buffer ``name`` back in one copy: host copies of its arrays by name."""
        host, layout = packed
        self._dev[name].copy_to_host(host)
        return {k: host[o:o + int(np.prod(shape))].reshape(shape).copy() for k, (o, shape) in layout.items()}

    def _compute_on(self, c, v, w, rig):
        if self._live:
            self.clear()
        nsph = c.shape[0]
        self._centres = c
        self._host_Fm = self._host_slip = None
        self._nsph = nsph
        if nsph == 0:
            self._Fm_prev_d = None
            return self._no_spheres(rig)
        fl = self.fluid
        fl.prepare()
        fl.resident_force()  # the device force field exists
        implicit = rig is not None
        inner = self.inner == "lattice"
        B, NL, S1, kid = self._B, self.n_markers, self.S1, self.kid
        M = nsph * NL
        N = fl.N
        NZ, NY, NX = fl.shape
        o = np.ceil(c + 0.5 - self._ext).astype(np.int64)
        if implicit:
            sph_agg, arm, mass, Iw, Iinv, va, wa, first, order = rig
            units_first = first
            units_sph = np.concatenate([np.sort(order[first[a]:first[a + 1]]) for a in range(mass.size)])
            v = w = np.zeros((1, 3))
        else:
            z2, z3 = np.zeros((1, 3)), np.zeros((1, 3, 3))
            sph_agg, arm, mass, Iw, Iinv, va, wa = np.zeros(1, dtype=np.int64), z2, np.ones(1), z3, z3, z2, z2
            first = order = np.zeros(2, dtype=np.int64)
            units_first = np.arange(nsph + 1, dtype=np.int64)
            units_sph = np.arange(nsph, dtype=np.int64)
        NA = mass.size
        have_prev = bool(inner and self.P_inner is not None and self.P_inner.shape == (nsph, 3))
        # the step's traffic: one buffer of floats (sphere and body states in, loads out), one of
        # integers
        zs3 = np.zeros((nsph, 3))
        st, st_pack = self._upload("state", dict(
            c=c, v=v, w=w, arm=arm, mass=mass, Iw=Iw, Iinv=Iinv, va=va, wa=wa,
            Pp=self.P_inner if have_prev else zs3, Lp=self.L_inner if have_prev else zs3,
            LD=np.zeros((6, nsph, 3)), P0=zs3, L0=zs3, vol=np.zeros(nsph), count=np.zeros(nsph),
            share=np.zeros((nsph, 6))), np.float64)
        ix, _ = self._upload("index", dict(o=o, sph_agg=sph_agg, first=first, order=order, unit_first=units_first,
                                           unit_sph=units_sph), np.int64)
        d_c, d_o, d_v, d_w = st["c"], ix["o"], st["v"], st["w"]
        d_sa, d_arm, d_mass, d_Iw, d_Iinv, d_va, d_wa = (ix["sph_agg"], st["arm"], st["mass"], st["Iw"], st["Iinv"],
                                                         st["va"], st["wa"])
        d_first, d_order, d_uf, d_us = ix["first"], ix["order"], ix["unit_first"], ix["unit_sph"]
        P0, L0, vol, count, LD, share = st["P0"], st["L0"], st["vol"], st["count"], st["LD"], st["share"]
        # per node and per box
        G = self._buf_d("G", (N + 1, 4), zero=True)
        U = self._buf_d("U", (N + 1, 4), zero=True)
        A = self._buf_d("A", (N + 1,), zero=True)
        node_of = self._buf_d("node_of", (nsph, B ** 3), np.int64)
        g = fl._g
        box_nodes[_grid(B ** 3, nsph)](d_o, B, self._d_dims, self._d_per, NY, NX, N, fl.d_f, fl._src[fl.parity],
                                       fl._read_wrap, fl._c64, fl._solid, g, node_of, G, U, A, fl._rows)
        alpha = self._buf_d("alpha", (nsph, B ** 3))
        if inner:
            inner_cells[_per_sphere(nsph)](d_c, d_o, B, self.a_input, node_of, G, g, alpha, A, P0, L0, vol, count)
        # markers
        self._fm_flip = not self._fm_flip
        Fm = self._buf_d("Fm_a" if self._fm_flip else "Fm_b", (M, 3))
        warm = bool(self.warm_start and self._Fm_prev_d is not None and self._Fm_prev_d.shape == (M, 3))
        Fm0 = self._Fm_prev_d if warm else Fm
        W = self._buf_d("W", (M, 3 * S1))
        T0 = self._buf_d("T0", (M,), np.int64)
        mnorm, rm, beta = self._buf_d("mnorm", (M,)), self._buf_d("rm", (M,)), self._buf_d("beta", (M,))
        e = self._buf_d("e", (M, 3))
        slip = self._buf_d("slip", (M,), zero=True)
        dFm = [self._buf_d("dFm0", (M, 3)), self._buf_d("dFm1", (M, 3))]
        marker_stencils[_grid1(M)](d_c, d_o, B, kid, self._offs, node_of, G, A, not warm, W, T0, mnorm, rm, beta, Fm)
        # the loads before the passes
        nunit = units_first.size - 1
        start_loads[_grid1(nunit)](d_uf, d_us, have_prev, implicit, P0, L0, st["Pp"], st["Lp"], LD, d_sa, d_arm,
                                   d_mass, d_Iinv, d_va, d_wa)
        esum = self._buf_d("esum", (nsph, 6), zero=True)
        csum = self._buf_d("csum", (nsph, 10), zero=True)
        sums = self._buf_d("sums", (nsph, 6))
        now = self._buf_d("now", (nsph, 6), zero=True)
        A0 = self._buf_d("A0", (NA, 6, 6))
        xs = self._buf_d("xs", (NA, 6), zero=True)
        dV = self.dV
        n_iter = self.n_iter
        final_slip = self.measure_slip

        def interp(it, want_slip):
            interpolate[_grid1(M)](B, kid, self._offs, node_of, U, W, T0, implicit, d_v, d_w, d_sa, d_arm, d_va,
                                   d_wa, want_slip, e, slip)
            if implicit:
                solve_sums[_per_sphere(nsph)](self._offs, e, rm, beta, dV, it == 0, esum, csum)

        def forces_and_spread(it):
            k = dFm[it & 1]
            marker_forces[_grid1(M)](self._offs, it < 0, implicit, rm, e, d_sa, d_arm, xs, Fm0, Fm, k)
            force_sums[_per_sphere(nsph)](self._offs, k, sums)
            spread[_grid1(M)](B, kid, NL, N, node_of, W, T0, dV, k, U)
            if inner:
                inner_share[_per_sphere(nsph)](d_c, d_o, B, node_of, alpha, G, U, g, now)
            apply_loads[_grid1(nunit)](d_uf, d_us, inner, implicit, now, share, sums, dV, LD, d_sa, d_arm, d_mass,
                                       d_Iinv, d_va, d_wa)

        for it in range(-1 if warm else 0, n_iter + 1):
            if it >= 0:
                interp(it, it == n_iter or (it == n_iter - 1 and not final_slip))
                if it == n_iter:
                    break
                if implicit:
                    solve_bodies[_grid1(NA)](it, d_first, d_order, d_arm, d_mass, d_Iw, A0, csum, esum, xs)
            forces_and_spread(it)
            if it == n_iter - 1 and not final_slip:
                break
        node_force[_grid(B ** 3, nsph)](B, N, node_of, fl._solid, G, U, g, fl._force)
        self._live = True
        self._runs = None
        self._Fm_prev_d = Fm if self.warm_start else None
        # the outputs, in one copy
        out = self._download("state", st_pack)
        ld = out["LD"]
        F, T = ld[0], ld[1]
        self.F_ibm, self.T_ibm = ld[2], ld[3]
        self.F_inner, self.T_inner = F - ld[2], T - ld[3]
        if inner:
            self.P_inner, self.L_inner = out["P0"] + ld[4], out["L0"] + ld[5]
            self.inner_volume = out["vol"]
            self.n_inner_cells = int(out["count"].sum())
        else:
            self.n_inner_cells = 0
        if implicit:
            self.v_end, self.omega_end = out["va"], out["wa"]
            self.L_end = np.einsum("aij,aj->ai", Iw, self.omega_end)
        return F, T
