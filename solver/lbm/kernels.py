"""Numba kernels of the fluid step: plain functions on flat arrays.

The populations are one flat array ``f`` of 19 blocks of N = NZ*NY*NX padded nodes, stored as
deviations from the rest weights (f_q - w_q), streamed in place with the AA pattern:
an even step reads and writes each node's own slots (writing direction q into slot opposite[q]),
an odd step pulls from and pushes to the neighbours. Both are the same fused kernel
``stream_collide`` with per-direction read and write offsets; ``fluid.py`` picks them.

The kernel works along x-runs of fluid nodes in chunks of ``CH`` nodes: it copies the 19 source
rows (and the 3 rows of the force field, on the forced x-runs only) into a small buffer whose
layout is known at compile time, collides there, and copies the rows out. Those copy and collision
loops are what LLVM vectorises.
Indices are unsigned so that numba emits no negative-index wraparound in the inner loops. Every
constant reaches the kernel in the array dtype (``prm``), so float32 arithmetic stays float32.

Collision: two-relaxation-time (TRT) with Guo's forcing split into even and odd parts, velocity
u = (j + F/2)/rho from the pre-collision populations (see ``solver/lbm/collision.py``).
"""
import math

import numpy as np
from numba import prange

from . import lattice
from .. import jit
from ..jit import prefetch

#: chunk length along x (compile-time constant: buffer offsets and the collision loop's trip
#: count are constants, which is what lets LLVM vectorise). 120 splits the paper's rows of 240
#: into two chunks; a shorter last chunk is collided over all CH slots (wasted, harmless work).
CH = 120
NQ = lattice.Q
NROW = NQ + 3  # 19 populations + 3 force components


def row_offsets(n_rows, chunk, first=0):
    """Offsets ``k * chunk`` (unsigned, compile-time constants of the kernels) of the rows
    ``first..n_rows - 1`` of a chunk buffer."""
    return tuple(np.uint64(k * chunk) for k in range(first, n_rows))


#: offset of row k (direction q = k < 19, force component k - 19) of the ``stream_collide`` buffer
(O0, O1, O2, O3, O4, O5, O6, O7, O8, O9, O10, O11, O12, O13, O14, O15, O16, O17, O18,
 O19, O20, O21) = row_offsets(NROW, CH)
CHU = np.uint64(CH)
_CX = lattice.c[:, 0].copy()

#: order of the entries of the ``prm`` array
PRM_NAMES = ("sp", "sm", "ap", "am", "gx", "gy", "gz", "w0", "w1", "w2",
             "half", "one", "three", "c45", "c15", "nine")


def params(s_plus, s_minus, body_force, dtype):
    """The constants of ``stream_collide`` as an array of the population dtype."""
    gx, gy, gz = body_force
    vals = dict(sp=s_plus, sm=s_minus, ap=1.0 - 0.5 * s_plus, am=1.0 - 0.5 * s_minus,
                gx=gx, gy=gy, gz=gz, w0=lattice.w[0], w1=lattice.w[1], w2=lattice.w[7],
                half=0.5, one=1.0, three=3.0, c45=4.5, c15=1.5, nine=9.0)
    return np.array([vals[k] for k in PRM_NAMES], dtype=dtype)


#: what ``_force_rows`` does on the forced span of a chunk
LOAD, CLEAR, PREFETCH = 0, 1, 2


@jit.inline
def _force_span(xs, m, first, last, run_x0, run_len, nx_per):
    """[lo, hi): the smallest x-interval of the chunk [xs, xs + m) of one row that holds all its
    nodes on the forced x-runs ``first..last - 1`` of the row (lo >= hi: none). A run is
    ``run_len`` nodes from padded x ``run_x0`` on; with ``nx_per`` = nx > 0 it may pass x = nx
    and go on at x = 1 (periodic x)."""
    xe = xs + m
    lo, hi = xe, xs
    for t in range(first, last):
        a = run_x0[t]
        e = a + run_len[t]
        if a < xe and e > xs:
            lo = min(lo, max(a, xs))
            hi = max(hi, min(e, xe))
        if nx_per > 0 and e > nx_per + 1 and xs < e - nx_per:  # the part past x = nx, from x = 1
            lo = xs
            hi = max(hi, min(e - nx_per, xe))
    return lo, hi


@jit.inline
def _force_rows(buf, force, N, fnode, xs, lo, hi, line, mode):
    """On the nodes [lo, hi) of the chunk that starts at x = xs (field index ``fnode``): copy the
    three force components into the force rows of the chunk buffer (``mode`` LOAD), zero them
    there (CLEAR), or prefetch them (PREFETCH; ``line``: entries per cache line)."""
    i0 = np.uint64(lo - xs)
    n = np.uint64(hi - lo)
    for k in range(3):
        so = np.uint64(k * N + fnode) + i0
        qo = np.uint64((NQ + k) * CH) + i0
        if mode == LOAD:
            for i in range(n):
                buf[qo + i] = force[so + i]
        elif mode == CLEAR:
            for i in range(n):
                buf[qo + i] = 0.0
        else:
            for i in range(0, hi - lo, line):
                prefetch(force, so + np.uint64(i))
            prefetch(force, so + n - np.uint64(1))


@jit.inline
def _force_pieces(buf, force, K, xs, m, first, last, run_x0, run_len, run_base, nx_per, line, mode):
    """Compact force (``force[k * K + slot]``, component k of slot ``slot``; the slots of run t
    are ``run_base[t]..``, in the run's order): copy the pieces of the forced x-runs
    ``first..last - 1`` of the row that lie in the chunk [xs, xs + m) into the force rows of the
    chunk buffer (``mode`` LOAD; the rows are zero off them: CLEAR leaves them so), or prefetch
    them (PREFETCH). A run past x = nx goes on at x = 1 (``nx_per`` = nx > 0)."""
    xe = xs + m
    for t in range(first, last):
        a = run_x0[t]
        e = a + run_len[t]
        for part in range(2):
            if part == 0:  # from x0 on (up to x = nx when x is periodic)
                p0, p1, sb = max(a, xs), min(e if nx_per == 0 else min(e, nx_per + 1), xe), run_base[t] - a
            else:  # past x = nx: from x = 1 on
                if nx_per == 0 or e <= nx_per + 1:
                    break
                p0, p1, sb = max(1, xs), min(e - nx_per, xe), run_base[t] + nx_per - a
            if p1 <= p0:
                continue
            n = np.uint64(p1 - p0)
            for k in range(3):
                so = np.uint64(k * K + sb + p0)
                if mode == LOAD:
                    qo = np.uint64((NQ + k) * CH + p0 - xs)
                    for i in range(n):
                        buf[qo + i] = force[so + i]
                else:
                    for i in range(0, p1 - p0, line):
                        prefetch(force, so + np.uint64(i))
                    prefetch(force, so + n - np.uint64(1))


@jit.inline
def _copy_in(f, src_off, node, xs, m, wrap, cx, buf, stride):
    """The pre-collision populations of the m nodes of a row from padded x ``xs`` on (flat
    population index ``node`` of the first, layout f[z][y][q][x]) into ``buf``, direction q at
    ``q * stride``; ``wrap`` > 0 (odd parity, periodic x) folds the neighbours across x = nx
    into the first and last node (``cx``: x-components of the directions)."""
    n = np.uint64(m)
    for q in range(NQ):
        so = np.uint64(src_off[q] + node)
        qo = np.uint64(q * stride)
        for i in range(n):
            buf[qo + i] = f[so + i]
        if wrap > 0:
            if xs == 1 and cx[q] == 1:
                buf[qo] = f[so + np.uint64(wrap)]
            if xs + m == wrap + 1 and cx[q] == -1:
                buf[qo + n - np.uint64(1)] = f[so + n - np.uint64(1 + wrap)]


@jit.inline
def _node_state(rho, jx, jy, jz, fx, fy, fz, k):
    """Guo velocity u = (j + F/2)/rho of a node from its density, momentum j and force F, and
    the terms its collision shares: returns (ux, uy, uz, rho - 1, 1.5 u^2, 3 u.F) (``k`` =
    (1/2, 1, 3, 1.5) in the population dtype). One definition for the CPU kernel and the device
    kernel (``solver/cuda/kernels.py``)."""
    half, one, three, c15 = k
    inv = one / rho
    ux = (jx + half * fx) * inv
    uy = (jy + half * fy) * inv
    uz = (jz + half * fz) * inv
    usq = c15 * (ux * ux + uy * uy + uz * uz)
    uf = three * (ux * fx + uy * fy + uz * fz)
    return ux, uy, uz, rho - one, usq, uf


@jit.inline
def _collide_pair(ga, gb, cu, cf, w, st, k):
    """TRT collision with Guo forcing of a pair of opposite directions (c, -c) with weight ``w``:
    the new (g_c, g_-c) from the pre-collision deviations ``ga``, ``gb``, cu = c.u, cf = c.F,
    ``st`` = (rho - 1, rho, 1.5 u^2, 3 u.F) of the node and ``k`` = (s+, s-, 1 - s+/2, 1 - s-/2,
    1/2, 3, 4.5, 9). Even part: the deviation of (ga + gb)/2 from its equilibrium, relaxed with
    s+, plus the even forcing term; odd part likewise with s-. One definition for the nine
    pairs of D3Q19 (inlined: the kernel's loop vectorises as before)."""
    rm1, rho, usq, uf = st
    sp, sm, ap, am, half, three, c45, nine = k
    dp = sp * (half * (ga + gb) - w * (rm1 + rho * (c45 * cu * cu - usq))) - ap * w * (nine * cu * cf - uf)
    dm = sm * (half * (ga - gb) - w * three * rho * cu) - am * w * three * cf
    return ga - dp - dm, gb - dp + dm


@jit.parallel_fma
def stream_collide(f, force, frow_first, frun_x0, frun_len, frun_base, compact, nx_per, segs, NX, src_off, dst_off,
                   cx, wrap, prm, nblk, line):
    """One fused stream + TRT collision + Guo forcing step over all fluid x-runs ``segs``.

    f: flat populations (deviations); force: the node force (added to the uniform body force)
    on the forced x-runs: those of row r (= z*NY + y) are ``frow_first[r]..frow_first[r + 1] -
    1``, run t covering ``frun_len[t]`` nodes from padded x ``frun_x0[t]`` on (past x = nx on at
    x = 1 when ``nx_per`` = nx > 0). ``compact``: ``force`` holds 3 K values, component k of the
    slot s at k K + s, the slots of run t ``frun_base[t]..`` (``_force_pieces``); else ``force``
    is the flat (3, N) field, zero off the runs, and per chunk the span from the first to the last
    forced node is read. Either is prefetched while the chunk before collides (without the
    prefetch, each forced row costs three cache misses: that, not the bytes, is what a force read
    costs); rows without runs are not read (no runs: no force; ``force`` may then be a dummy of 3
    entries).
    segs (nseg, 3): row r = z*NY + y, x_start, x_stop (padded indices); NX: padded row length;
    src_off / dst_off (19,): offset
    of the slot that direction q is read from / written to, relative to the node's flat index;
    cx (19,): x-components of the velocities; wrap: nx for a periodic x axis (the first and last
    node of a row then read and write across the periodic boundary), 0 otherwise.
    """
    nseg = segs.shape[0]
    N = force.size // 3
    sp, sm, ap, am = prm[0], prm[1], prm[2], prm[3]
    gx, gy, gz = prm[4], prm[5], prm[6]
    w0, w1, w2 = prm[7], prm[8], prm[9]
    half, one, three, c45, c15, nine = prm[10], prm[11], prm[12], prm[13], prm[14], prm[15]
    for b in prange(nblk):
        buf = np.zeros(NROW * CH, dtype=f.dtype)
        s_begin = (b * nseg) // nblk
        s_end = ((b + 1) * nseg) // nblk
        for s in range(s_begin, s_end):
            row, x_start, x_stop = segs[s, 0], segs[s, 1], segs[s, 2]
            for xs in range(x_start, x_stop, CH):
                m = min(CH, x_stop - xs)
                n = np.uint64(m)
                node = row * NQ * NX + xs  # population index of slot 0
                fnode = row * NX + xs  # field index
                _copy_in(f, src_off, node, xs, m, wrap, cx, buf, CH)
                flo, fhi = _force_span(xs, m, frow_first[row], frow_first[row + 1], frun_x0, frun_len, nx_per)
                if fhi > flo:
                    if compact:
                        _force_pieces(buf, force, N, xs, m, frow_first[row], frow_first[row + 1], frun_x0, frun_len,
                                      frun_base, nx_per, line, LOAD)
                    else:
                        _force_rows(buf, force, N, fnode, xs, flo, fhi, line, LOAD)
                # prefetch the next chunk's rows (and its forced pieces) while this one collides
                nrow = -1
                if xs + CH < x_stop:
                    nrow, nxs = row, xs + CH
                elif s + 1 < s_end:
                    nrow, nxs = segs[s + 1, 0], segs[s + 1, 1]
                if nrow >= 0:
                    nxt = nrow * NQ * NX + nxs
                    for q in range(NQ):
                        p0 = src_off[q] + nxt
                        for k in range(0, CH + line, line):
                            prefetch(f, np.uint64(p0 + k))
                    plo, phi = _force_span(nxs, CH, frow_first[nrow], frow_first[nrow + 1], frun_x0, frun_len,
                                           nx_per)
                    if phi > plo:
                        if compact:
                            _force_pieces(buf, force, N, nxs, CH, frow_first[nrow], frow_first[nrow + 1], frun_x0,
                                          frun_len, frun_base, nx_per, line, PREFETCH)
                        else:
                            _force_rows(buf, force, N, nrow * NX + nxs, nxs, plo, phi, line, PREFETCH)
                for i in range(CHU):
                    g0 = buf[i + O0]
                    g1 = buf[i + O1]
                    g2 = buf[i + O2]
                    g3 = buf[i + O3]
                    g4 = buf[i + O4]
                    g5 = buf[i + O5]
                    g6 = buf[i + O6]
                    g7 = buf[i + O7]
                    g8 = buf[i + O8]
                    g9 = buf[i + O9]
                    g10 = buf[i + O10]
                    g11 = buf[i + O11]
                    g12 = buf[i + O12]
                    g13 = buf[i + O13]
                    g14 = buf[i + O14]
                    g15 = buf[i + O15]
                    g16 = buf[i + O16]
                    g17 = buf[i + O17]
                    g18 = buf[i + O18]
                    fx = gx + buf[i + O19]
                    fy = gy + buf[i + O20]
                    fz = gz + buf[i + O21]
                    rho = one + (g0 + g1 + g2 + g3 + g4 + g5 + g6 + g7 + g8 + g9 + g10 + g11 + g12 + g13 + g14 + g15 + g16 + g17 + g18)
                    jx = g1 - g2 + g7 - g8 + g9 - g10 + g11 - g12 + g13 - g14
                    jy = g3 - g4 + g7 - g8 - g9 + g10 + g15 - g16 + g17 - g18
                    jz = g5 - g6 + g11 - g12 - g13 + g14 + g15 - g16 - g17 + g18
                    ux, uy, uz, rm1, usq, uf = _node_state(rho, jx, jy, jz, fx, fy, fz, (half, one, three, c15))
                    st = (rm1, rho, usq, uf)
                    trt = (sp, sm, ap, am, half, three, c45, nine)
                    buf[i + O0] = g0 - sp * (g0 - w0 * (rm1 - rho * usq)) - ap * w0 * uf
                    buf[i + O1], buf[i + O2] = _collide_pair(g1, g2, ux, fx, w1, st, trt)
                    buf[i + O3], buf[i + O4] = _collide_pair(g3, g4, uy, fy, w1, st, trt)
                    buf[i + O5], buf[i + O6] = _collide_pair(g5, g6, uz, fz, w1, st, trt)
                    buf[i + O7], buf[i + O8] = _collide_pair(g7, g8, ux + uy, fx + fy, w2, st, trt)
                    buf[i + O9], buf[i + O10] = _collide_pair(g9, g10, ux - uy, fx - fy, w2, st, trt)
                    buf[i + O11], buf[i + O12] = _collide_pair(g11, g12, ux + uz, fx + fz, w2, st, trt)
                    buf[i + O13], buf[i + O14] = _collide_pair(g13, g14, ux - uz, fx - fz, w2, st, trt)
                    buf[i + O15], buf[i + O16] = _collide_pair(g15, g16, uy + uz, fy + fz, w2, st, trt)
                    buf[i + O17], buf[i + O18] = _collide_pair(g17, g18, uy - uz, fy - fz, w2, st, trt)

                for q in range(NQ):
                    do = np.uint64(dst_off[q] + node)
                    qo = np.uint64(q * CH)
                    for i in range(n):
                        f[do + i] = buf[qo + i]
                    if wrap > 0:
                        if xs == 1 and cx[q] == -1:
                            f[do + np.uint64(wrap)] = buf[qo]
                        if xs + m == wrap + 1 and cx[q] == 1:
                            f[do + n - np.uint64(1 + wrap)] = buf[qo + n - np.uint64(1)]
                if fhi > flo:
                    _force_rows(buf, force, N, fnode, xs, flo, fhi, line, CLEAR)


@jit.parallel
def fill_links(f, NX, run_q, run_dst, run_src, run_len, run_corr, opp, inward):
    """Half-way bounce-back (with Ladd's moving-wall term) on runs of boundary links.

    A run is ``run_len`` consecutive links of direction q (pointing from solid node s into fluid
    node x). ``inward``: copy the reflected population from the solid ghost slot into the fluid
    node (before an even step); otherwise copy it from the fluid node into the ghost slot that the
    odd step pulls from. run_dst / run_src are population indices of slot 0 of the first node;
    slot q lies q*NX further.
    """
    for r in prange(run_q.size):
        q = run_q[r]
        qb = opp[q]
        corr = run_corr[r]
        d0 = q * NX + run_dst[r]
        s0 = qb * NX + run_src[r]
        if inward:
            for i in range(run_len[r]):
                f[d0 + i] = f[s0 + i] + corr
        else:
            for i in range(run_len[r]):
                f[s0 + i] = f[d0 + i] + corr


@jit.kernel
def link_momentum(f, NX, run_q, run_dst, run_src, run_len, run_corr, opp, inward, c, w):
    """Momentum that the fluid gives to the solid in one step (momentum exchange,
    sum over links of c_out (2 f*_out + corr)), read before ``fill_links``."""
    out = np.zeros(3)
    for r in range(run_q.size):
        q = run_q[r]
        qb = opp[q]
        base = qb * NX + run_src[r] if inward else q * NX + run_dst[r]
        tot = 0.0
        for i in range(run_len[r]):
            tot += 2.0 * (f[base + i] + w[qb]) + run_corr[r]
        for k in range(3):
            out[k] += c[qb, k] * tot
    return out


@jit.parallel
def copy_rows(f, NX, slots, src_rows, dst_rows):
    """Periodic images along y or z: copy slot ``slots[k]`` of row ``src_rows[k]`` (all NX nodes)
    to the same slot of row ``dst_rows[k]``."""
    for k in prange(slots.size):
        s0 = (src_rows[k] * NQ + slots[k]) * NX
        d0 = (dst_rows[k] * NQ + slots[k]) * NX
        for i in range(NX):
            f[d0 + i] = f[s0 + i]


@jit.inline
def _read_index(src_off, q, n, cx, NX, wrap):
    """Where the pre-collision population q of field node n sits (periodic x folded in)."""
    px = n % NX
    idx = src_off[q] + (n - px) * NQ + px
    if wrap > 0:
        if px == 1 and cx > 0:
            idx += wrap
        elif px == wrap and cx < 0:
            idx -= wrap
    return idx


@jit.parallel
def moments(f, src_off, NX, wrap, nodes, c, rho, j):
    """Density and momentum sum_q c_q f_q of the pre-collision populations at flat ``nodes``
    (no force shift)."""
    for k in prange(nodes.size):
        n = nodes[k]
        r = 1.0
        jx = 0.0
        jy = 0.0
        jz = 0.0
        for q in range(c.shape[0]):
            g = f[_read_index(src_off, q, n, c[q, 0], NX, wrap)]
            r += g
            jx += c[q, 0] * g
            jy += c[q, 1] * g
            jz += c[q, 2] * g
        rho[k] = r
        j[0, k] = jx
        j[1, k] = jy
        j[2, k] = jz


@jit.parallel
def second_moments(f, src_off, NX, wrap, nodes, c, out):
    """Pre-collision second moments sum_q c_qa c_qb f_q (xx, yy, zz, xy, xz, yz) at ``nodes``,
    of the deviations (the rest part cs^2 delta_ab is not included)."""
    for k in prange(nodes.size):
        n = nodes[k]
        for m in range(6):
            out[m, k] = 0.0
        for q in range(c.shape[0]):
            g = f[_read_index(src_off, q, n, c[q, 0], NX, wrap)]
            cx, cy, cz = c[q, 0], c[q, 1], c[q, 2]
            out[0, k] += cx * cx * g
            out[1, k] += cy * cy * g
            out[2, k] += cz * cz * g
            out[3, k] += cx * cy * g
            out[4, k] += cx * cz * g
            out[5, k] += cy * cz * g


@jit.parallel
def gather_populations(f, src_off, NX, wrap, nodes, out):
    """Pre-collision populations (deviations) of every direction at flat ``nodes``: out (19, n)."""
    for k in prange(nodes.size):
        n = nodes[k]
        for q in range(out.shape[0]):
            out[q, k] = f[_read_index(src_off, q, n, _CX[q], NX, wrap)]


#: chunk length of ``moments_runs`` (compile-time constant of its local buffer)
CHM = 64
#: offset of the row of direction q = 1..18 of the ``moments_runs`` buffer
(O1C, O2C, O3C, O4C, O5C, O6C, O7C, O8C, O9C, O10C, O11C, O12C, O13C, O14C, O15C, O16C, O17C,
 O18C) = row_offsets(NQ, CHM, 1)


@jit.inline
def _row_moments(f, src_off, node, xs, m, wrap, buf, acc):
    """Density and momentum (no force shift) of the m <= CHM nodes of a row from padded x ``xs``
    on (flat population index ``node`` of the first, layout f[z][y][q][x]) into ``acc[:, :m]`` =
    (jx, jy, jz, rho): the 19 population rows copied into ``buf``, then summed (both loops
    vectorise); ``wrap`` folds the periodic-x neighbours of the odd parity as in
    :func:`moments`."""
    n = np.uint64(m)
    _copy_in(f, src_off, node, xs, m, wrap, _CX, buf, CHM)
    for i in range(n):
        g0 = np.float64(buf[i])
        g1 = np.float64(buf[i + O1C])
        g2 = np.float64(buf[i + O2C])
        g3 = np.float64(buf[i + O3C])
        g4 = np.float64(buf[i + O4C])
        g5 = np.float64(buf[i + O5C])
        g6 = np.float64(buf[i + O6C])
        g7 = np.float64(buf[i + O7C])
        g8 = np.float64(buf[i + O8C])
        g9 = np.float64(buf[i + O9C])
        g10 = np.float64(buf[i + O10C])
        g11 = np.float64(buf[i + O11C])
        g12 = np.float64(buf[i + O12C])
        g13 = np.float64(buf[i + O13C])
        g14 = np.float64(buf[i + O14C])
        g15 = np.float64(buf[i + O15C])
        g16 = np.float64(buf[i + O16C])
        g17 = np.float64(buf[i + O17C])
        g18 = np.float64(buf[i + O18C])
        acc[0, i] = g1 - g2 + g7 - g8 + g9 - g10 + g11 - g12 + g13 - g14
        acc[1, i] = g3 - g4 + g7 - g8 - g9 + g10 + g15 - g16 + g17 - g18
        acc[2, i] = g5 - g6 + g11 - g12 - g13 + g14 + g15 - g16 - g17 + g18
        acc[3, i] = 1.0 + (g0 + g1 + g2 + g3 + g4 + g5 + g6 + g7 + g8 + g9 + g10 + g11 + g12
                           + g13 + g14 + g15 + g16 + g17 + g18)


@jit.inline
def prefetch_run(f, src_off, NX, row, x0, ln):
    """Prefetch every cache line of the 19 population rows of a run (its reads are scattered
    over 19 rows): one entry per 64 bytes and the last. (Only the first and the last entry of
    each row, as before, left the middle line of the rows of 14-17 nodes at a = 6 to a demand
    miss: the gather of ``moments_runs`` took 1.8 times as long, docs/performance-coupling.md.)"""
    p0 = row * NQ * NX + x0
    line = 64 // f.itemsize
    last = max(ln, 1) - 1
    for q in range(NQ):
        p = src_off[q] + p0
        for k in range(0, ln, line):
            prefetch(f, np.uint64(p + k))
        prefetch(f, np.uint64(p + last))


@jit.inline
def run_moments(f, src_off, NX, wrap, nx_periodic, row, x0, ln, ob, buf, acc, out):
    """Density and momentum of the ``ln`` nodes of one run (row ``row``, from padded x ``x0``
    on) into ``out[ob:ob + ln]`` (:func:`moments_runs`); ``buf`` (19 CHM), ``acc`` (4, CHM):
    work buffers."""
    done = 0
    while done < ln:
        xs = x0 + done
        if nx_periodic > 0 and xs > nx_periodic:
            xs -= nx_periodic
        m = min(ln - done, CHM)
        if nx_periodic > 0:
            m = min(m, nx_periodic + 1 - xs)  # a piece stops at x = nx
        _row_moments(f, src_off, row * NQ * NX + xs, xs, m, wrap, buf, acc)
        o = ob + done
        for i in range(m):
            out[o + i, 0] = acc[0, i]
            out[o + i, 1] = acc[1, i]
            out[o + i, 2] = acc[2, i]
            out[o + i, 3] = acc[3, i]
        done += m


@jit.parallel
def moments_runs(f, src_off, NX, wrap, nx_periodic, run_row, run_x0, run_len, run_base, nblk, out):
    """Density and momentum of the pre-collision populations on x-runs of nodes (no force shift).

    Run r covers ``run_len[r]`` nodes of row ``run_row[r]`` (= z*NY + y, padded) from padded x
    index ``run_x0[r]`` on; with ``nx_periodic`` = nx > 0 a run may pass x = nx and go on at
    x = 1 (periodic x). Node i of run r gets ``out[run_base[r] + i] = (jx, jy, jz, rho)``
    (float64). The 19 populations of a (z, y) row are adjacent rows of ``f`` (layout
    f[z][y][q][x]), so each run is read as 19 contiguous pieces (:func:`_row_moments`).
    Parallel over ``nblk`` blocks of consecutive runs.
    """
    nrun = run_row.size
    for b in prange(nblk):
        buf = np.empty(NQ * CHM, dtype=f.dtype)
        acc = np.empty((4, CHM))
        r_end = ((b + 1) * nrun) // nblk
        for r in range((b * nrun) // nblk, r_end):
            if r + 2 < r_end:  # the run after next
                prefetch_run(f, src_off, NX, run_row[r + 2], run_x0[r + 2], run_len[r + 2])
            run_moments(f, src_off, NX, wrap, nx_periodic, run_row[r], run_x0[r], run_len[r], run_base[r], buf, acc,
                        out)


@jit.inline
def _peak(best, where, u2, n):
    """The running peak (best, where) of |u|^2 after node n with ``u2``: a non-finite value
    replaces a finite peak (NaN, the first such node is kept), a larger one a smaller."""
    if not math.isfinite(u2):
        if math.isfinite(best):
            return math.nan, n
    elif u2 > best:
        return u2, n
    return best, where


@jit.parallel
def field_summary(f, src_off, NX, NY, NZ, nx, wrap, solid, g, out):
    """Per interior z plane (padded z = 1..NZ - 2) of the whole field: ``out[z]`` = (sum of rho,
    sum of ux, largest |u|^2, its flat padded node) over the fluid nodes (``solid`` false), with
    the Guo velocity u = (j + g/2) / rho of the uniform body force ``g``; a plane with a
    non-finite |u|^2 reports NaN and its first such node. Each row is read as 19 contiguous
    pieces (:func:`_row_moments`); the planes are reduced in z order by the caller, so the result
    does not depend on the thread count."""
    hx, hy, hz = 0.5 * g[0], 0.5 * g[1], 0.5 * g[2]
    for z in prange(1, NZ - 1):
        buf = np.empty(NQ * CHM, dtype=f.dtype)
        acc = np.empty((4, CHM))
        mass = 0.0
        sux = 0.0
        best = -1.0
        where = -1
        for y in range(1, NY - 1):
            row = z * NY + y
            xs = 1
            while xs <= nx:
                m = min(CHM, nx + 1 - xs)
                _row_moments(f, src_off, row * NQ * NX + xs, xs, m, wrap, buf, acc)
                n0 = row * NX + xs
                for i in range(m):
                    if solid[n0 + i]:
                        continue
                    rho = acc[3, i]
                    inv = 1.0 / rho
                    ux = (acc[0, i] + hx) * inv
                    uy = (acc[1, i] + hy) * inv
                    uz = (acc[2, i] + hz) * inv
                    mass += rho
                    sux += ux
                    best, where = _peak(best, where, ux * ux + uy * uy + uz * uz, n0 + i)
                xs += m
        out[z, 0] = mass
        out[z, 1] = sux
        out[z, 2] = best
        out[z, 3] = where
