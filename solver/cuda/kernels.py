"""CUDA kernels of the fluid (numba-cuda): plain functions on device arrays, one thread per node,
link or copied entry.

They work on the CPU backend's arrays in the CPU backend's layout (docs/architecture.md): one flat
population array ``f[z][y][q][x]`` of deviations from the rest weights, streamed in place with the
AA pattern through the per-parity source and destination offsets that ``solver.lbm.fluid.Fluid``
builds. On the device that layout is a structure of arrays with x fastest (the 19 slots of one
(y, z) row are 19 rows of NX contiguous values), so the threads of a block, consecutive in x, read
and write consecutive addresses of each direction; a checkpoint is the same array on either
backend.

The arithmetic is the CPU kernels' (``solver/lbm/kernels.py``): the pair collision
(``_collide_pair``), the node's Guo velocity (``_node_state``) and the read index with the
periodic-x fold (``_read_index``) are the CPU backend's own Python functions compiled for the
device; the moment sums run over the lattice
table in direction order, which is the order of the CPU's written-out sums. Constants reach the
kernels in the population dtype (``kernels.params``), so float32 stays float32. The compiled
kernels of one dtype come from :func:`for_dtype`.
"""
import functools
from types import SimpleNamespace

import numba
import numpy as np
from numba import cuda

from ..lbm import kernels as cpu
from ..lbm import lattice

NQ = lattice.Q
#: x-components of the velocities (a constant array of the kernels)
CX = np.ascontiguousarray(lattice.c[:, 0])

#: the CPU backend's inline helpers, compiled for the device
node_state = cuda.jit(device=True)(cpu._node_state.py_func)
collide_pair = cuda.jit(device=True)(cpu._collide_pair.py_func)
read_index = cuda.jit(device=True)(cpu._read_index.py_func)
peak = cuda.jit(device=True)(cpu._peak.py_func)


@cuda.jit(device=True)
def node_moments(f, src_off, n, c, NX, wrap):
    """Density and momentum (rho, jx, jy, jz), without the force shift, of the pre-collision
    populations of field node n, summed in float64 in direction order (as the CPU ``moments``)."""
    r = 1.0
    jx = 0.0
    jy = 0.0
    jz = 0.0
    for q in range(NQ):
        g = f[read_index(src_off, q, n, c[q, 0], NX, wrap)]
        r += g
        jx += c[q, 0] * g
        jy += c[q, 1] * g
        jz += c[q, 2] * g
    return r, jx, jy, jz


@functools.lru_cache(maxsize=None)
def for_dtype(dtype):
    """The kernels whose local buffers hold ``dtype`` (float32 or float64): a namespace with
    ``stream_collide`` (the others are dtype-generic and live at module level)."""
    T = numba.from_dtype(np.dtype(dtype))
    cvec = lattice.c.astype(dtype)  # constant arrays of the kernel: its products with them fold away

    @cuda.jit(device=True)
    def _node_step(f, force, forced_rows, src_off, dst_off, wrap, prm, NX, n, row, g):
        """The step of fluid node ``n`` (of row ``row``; ``g``: the thread's 19 scratch values)."""
        sp, sm, ap, am = prm[0], prm[1], prm[2], prm[3]
        w0, w1, w2 = prm[7], prm[8], prm[9]
        half, one, three, c45, c15, nine = prm[10], prm[11], prm[12], prm[13], prm[14], prm[15]
        for q in range(NQ):
            g[q] = f[read_index(src_off, q, n, CX[q], NX, wrap)]
        s = g[0]
        jx = cvec[0, 0] * g[0]
        jy = cvec[0, 1] * g[0]
        jz = cvec[0, 2] * g[0]
        for q in range(1, NQ):
            s += g[q]
            jx += cvec[q, 0] * g[q]
            jy += cvec[q, 1] * g[q]
            jz += cvec[q, 2] * g[q]
        fx, fy, fz = prm[4], prm[5], prm[6]
        if forced_rows[row]:
            N = force.size // 3
            fx += force[n]
            fy += force[N + n]
            fz += force[2 * N + n]
        rho = one + s
        ux, uy, uz, rm1, usq, uf = node_state(rho, jx, jy, jz, fx, fy, fz, (half, one, three, c15))
        st = (rm1, rho, usq, uf)
        trt = (sp, sm, ap, am, half, three, c45, nine)
        f[read_index(dst_off, 0, n, 0, NX, wrap)] = g[0] - sp * (g[0] - w0 * (rm1 - rho * usq)) - ap * w0 * uf
        for q in range(1, NQ, 2):
            cu = cvec[q, 0] * ux + cvec[q, 1] * uy + cvec[q, 2] * uz
            cf = cvec[q, 0] * fx + cvec[q, 1] * fy + cvec[q, 2] * fz
            a, b = collide_pair(g[q], g[q + 1], cu, cf, w1 if q < 7 else w2, st, trt)
            # the write index is the read index with the velocity reversed (AA pattern)
            f[read_index(dst_off, q, n, -CX[q], NX, wrap)] = a
            f[read_index(dst_off, q + 1, n, -CX[q + 1], NX, wrap)] = b

    @cuda.jit
    def stream_collide(f, force, forced_rows, solid, src_off, dst_off, wrap, prm, NX, NY, nx):
        """One fused stream + TRT collision + Guo forcing step of the fluid nodes of this thread
        (x from the block and thread index along x, y and z from the block's y and z index, each
        with the grid's stride: a full grid gives a node per thread, the simulator's single
        thread takes them all): the CPU ``stream_collide`` on each node. Reads its 19
        populations through ``src_off`` (periodic x folded in with ``wrap``), collides, writes
        them through ``dst_off``; the AA pattern makes the written slots the read ones, so nodes
        need no synchronisation. ``force``: flat (3, N) node force added to the uniform body
        force, read only on rows with ``forced_rows[row]`` set; ``solid``: the solid mask (solid
        nodes are skipped). The velocities (``cvec`` in the population dtype, ``CX``) are
        compile-time constants."""
        g = cuda.local.array(NQ, T)
        nz = f.size // (NQ * NX * NY) - 2
        for z in range(cuda.blockIdx.z, nz, cuda.gridDim.z):
            for y in range(cuda.blockIdx.y, NY - 2, cuda.gridDim.y):
                row = (z + 1) * NY + y + 1
                for i in range(cuda.blockIdx.x * cuda.blockDim.x + cuda.threadIdx.x, nx,
                               cuda.blockDim.x * cuda.gridDim.x):
                    n = row * NX + i + 1
                    if not solid[n]:
                        _node_step(f, force, forced_rows, src_off, dst_off, wrap, prm, NX, n, row, g)

    return SimpleNamespace(stream_collide=stream_collide)


@cuda.jit
def fill_links(f, NX, link_q, link_dst, link_src, link_corr, opp, inward):
    """Half-way bounce-back with Ladd's moving-wall term on one link per thread: the CPU
    ``fill_links`` on runs expanded to single links (population indices of slot 0 of the fluid
    node ``link_dst`` and of the solid node ``link_src``). ``inward``: from the solid ghost slot
    into the fluid node (before an even step); otherwise from the fluid node into the ghost
    slot the odd step pulls from."""
    for k in range(cuda.grid(1), link_q.size, cuda.gridsize(1)):
        q = link_q[k]
        d = q * NX + link_dst[k]
        s = opp[q] * NX + link_src[k]
        if inward:
            f[d] = f[s] + link_corr[k]
        else:
            f[s] = f[d] + link_corr[k]


@cuda.jit
def copy_rows(f, NX, slots, src_rows, dst_rows):
    """Periodic images along y or z, one copied value per thread (x along the grid's x, the
    entry k along its y): slot ``slots[k]`` of row ``src_rows[k]`` to row ``dst_rows[k]`` (the
    CPU ``copy_rows``)."""
    for k in range(cuda.blockIdx.y, slots.size, cuda.gridDim.y):
        for i in range(cuda.blockIdx.x * cuda.blockDim.x + cuda.threadIdx.x, NX, cuda.blockDim.x * cuda.gridDim.x):
            f[(dst_rows[k] * NQ + slots[k]) * NX + i] = f[(src_rows[k] * NQ + slots[k]) * NX + i]


@cuda.jit
def moments(f, src_off, NX, wrap, nodes, c, out):
    """Density and momentum (no force shift) of the pre-collision populations at flat padded
    ``nodes``, one node per thread, summed in float64 in direction order (the CPU ``moments``):
    ``out[k] = (jx, jy, jz, rho)``."""
    for k in range(cuda.grid(1), nodes.size, cuda.gridsize(1)):
        r, jx, jy, jz = node_moments(f, src_off, nodes[k], c, NX, wrap)
        out[k, 0] = jx
        out[k, 1] = jy
        out[k, 2] = jz
        out[k, 3] = r


@cuda.jit
def second_moments(f, src_off, NX, wrap, nodes, c, out):
    """Pre-collision second moments of the deviations, sum_q c_qa c_qb f_q (xx, yy, zz, xy,
    xz, yz), at ``nodes``, one node per thread: out (6, n) float64 (the CPU
    ``second_moments``)."""
    for k in range(cuda.grid(1), nodes.size, cuda.gridsize(1)):
        n = nodes[k]
        m0 = m1 = m2 = m3 = m4 = m5 = 0.0
        for q in range(NQ):
            g = f[read_index(src_off, q, n, c[q, 0], NX, wrap)]
            cx, cy, cz = c[q, 0], c[q, 1], c[q, 2]
            m0 += cx * cx * g
            m1 += cy * cy * g
            m2 += cz * cz * g
            m3 += cx * cy * g
            m4 += cx * cz * g
            m5 += cy * cz * g
        out[0, k] = m0
        out[1, k] = m1
        out[2, k] = m2
        out[3, k] = m3
        out[4, k] = m4
        out[5, k] = m5


@cuda.jit
def gather_populations(f, src_off, NX, wrap, nodes, cx, out):
    """Pre-collision populations (deviations) of every direction at ``nodes``: out (19, n)."""
    for k in range(cuda.grid(1), nodes.size, cuda.gridsize(1)):
        for q in range(NQ):
            out[q, k] = f[read_index(src_off, q, nodes[k], cx[q], NX, wrap)]


@cuda.jit
def row_summary(f, src_off, NX, NY, nx, wrap, solid, c, g, out):
    """Per interior row (z, y), one row per thread (y along the grid's x, z along its y): the
    partial sums of the CPU ``field_summary`` over the row's fluid nodes, ``out[z, y]`` = (sum
    of rho, sum of ux, largest |u|^2, its flat padded node), u = (j + g/2)/rho; a row with a
    non-finite |u|^2 reports NaN and its first such node. The caller reduces the rows of a
    plane in y order, which gives the CPU's per-plane partials (to round-off)."""
    hx, hy, hz = 0.5 * g[0], 0.5 * g[1], 0.5 * g[2]
    for z in range(cuda.blockIdx.y + 1, out.shape[0] - 1, cuda.gridDim.y):
        for y in range(cuda.grid(1) + 1, NY - 1, cuda.gridsize(1)):
            _row_partials(f, src_off, NX, NY, nx, wrap, solid, c, hx, hy, hz, z, y, out)


@cuda.jit(device=True)
def _row_partials(f, src_off, NX, NY, nx, wrap, solid, c, hx, hy, hz, z, y, out):
    """``out[z, y]`` of :func:`row_summary`: the partial sums over the fluid nodes of row (z, y)."""
    mass = 0.0
    sux = 0.0
    best = -1.0
    where = -1
    for x in range(1, nx + 1):
        n = (z * NY + y) * NX + x
        if solid[n]:
            continue
        r, jx, jy, jz = node_moments(f, src_off, n, c, NX, wrap)
        inv = 1.0 / r
        ux = (jx + hx) * inv
        uy = (jy + hy) * inv
        uz = (jz + hz) * inv
        mass += r
        sux += ux
        best, where = peak(best, where, ux * ux + uy * uy + uz * uz, n)
    out[z, y, 0] = mass
    out[z, y, 1] = sux
    out[z, y, 2] = best
    out[z, y, 3] = where


@cuda.jit
def link_momentum(f, NX, link_q, link_dst, link_src, link_corr, opp, inward, c, w, out):
    """Momentum the fluid gives to the solid in the coming step (momentum exchange), one link
    per thread, added atomically into ``out`` (3,) float64: c_out (2 f*_out + corr), read
    before :func:`fill_links` (the CPU ``link_momentum``; the order of the additions is the
    scheduler's, so the sum differs from the CPU's by round-off)."""
    for k in range(cuda.grid(1), link_q.size, cuda.gridsize(1)):
        q = link_q[k]
        qb = opp[q]
        base = qb * NX + link_src[k] if inward else q * NX + link_dst[k]
        tot = 2.0 * (f[base] + w[qb]) + link_corr[k]
        cuda.atomic.add(out, 0, c[qb, 0] * tot)
        cuda.atomic.add(out, 1, c[qb, 1] * tot)
        cuda.atomic.add(out, 2, c[qb, 2] * tot)


@cuda.jit
def scatter_force(field, forced_rows, NX, nodes, values):
    """Node force into the dense (3, N) device field at flat padded ``nodes``, one node per
    thread (``values`` (3, n)), and flag the nodes' rows for ``stream_collide``."""
    N = field.size // 3
    for k in range(cuda.grid(1), nodes.size, cuda.gridsize(1)):
        n = nodes[k]
        field[n] = values[0, k]
        field[N + n] = values[1, k]
        field[2 * N + n] = values[2, k]
        forced_rows[n // NX] = 1


@cuda.jit
def clear_force(field, forced_rows, NX, nodes):
    """Zero the force field at ``nodes`` and their row flags (after the step that read them)."""
    N = field.size // 3
    for k in range(cuda.grid(1), nodes.size, cuda.gridsize(1)):
        n = nodes[k]
        field[n] = 0.0
        field[N + n] = 0.0
        field[2 * N + n] = 0.0
        forced_rows[n // NX] = 0


@cuda.jit
def copy_array(dst, src):
    """dst[i] = src[i], one element per thread: the device's copy bandwidth as a kernel sees it
    (scripts/gpu_check.py)."""
    i = cuda.grid(1)
    if i < src.size:
        dst[i] = src[i]
