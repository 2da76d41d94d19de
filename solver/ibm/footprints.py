"""Footprints of the spheres on the lattice, and the x-runs of nodes that the forcing works on.

Every sphere owns a box of B^3 padded nodes (origin ``o``) that holds its footprint: the stencil
nodes of its markers and its inner cells, per (z, y) row of the box an x-interval. The intervals
of all spheres are merged row by row into x-runs of distinct nodes; the runs number the local
"slots" 0..K-1 (slot K is a dummy that stands for nodes outside the fluid interior), cluster by
cluster so that the data of a cluster is contiguous (within a cluster in row order, so that the
slots of a z-slab of a large cluster, which one worker spreads into, are contiguous too).
``Fluid.moments_on_runs`` reads rho and j on the runs, each run as 19 contiguous rows of the
population array (layout f[z][y][q][x]), once per step. ``Tbox`` maps a node of a sphere's box to
its slot. Per slot the velocity and 1/(2 rho) sit together (U = (ux, uy, uz, h)); solid nodes
and nodes outside the fluid hold zeros, so they take no weight and get no force.

The node force stays on the slots (:func:`node_force`: 3 K values in the fluid dtype), and
``Fluid.step(ibm.node_force, ibm.slot_runs)`` reads it along the runs; no field-sized array is
written or cleared.
"""
import math

import numpy as np

from .. import jit
from ..jit import prange


@jit.inline
def padded_index(p, n, periodic):
    """Padded index p (1..n inside) of one axis wrapped when the axis is periodic, and whether it
    lies in the interior."""
    if periodic != 0:
        return (p - 1) % n + 1, True
    return p, 1 <= p <= n


@jit.parallel
def footprints(c, ext, r_m, hw, R_in, B, dims, periodic, NY, o, row_id, xa, xb):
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
            pz, okz = padded_index(o[i, 2] + dz, dims[2], periodic[2])
            for dy in range(B):
                Dy = o[i, 1] + dy - 0.5 - c[i, 1]
                py, oky = padded_index(o[i, 1] + dy, dims[1], periodic[1])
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
def _bucket_intervals(fp, nx, per_x, nrows, sph_cl, work, fill):
    """The footprint intervals of all spheres, bucketed by row: those of row r are entries
    ``cnt[r]..cnt[r + 1] - 1`` of (ent_s, ent_l, ent_c) = (first padded x, length, cluster), with
    ``work`` = (cnt, ent_s, ent_l, ent_c); wrapped into 1..nx when x is periodic, clipped to it
    otherwise (length 0: beyond a wall). ``fill`` (nrows) is a work array."""
    row_id, xa, o = fp.row_id, fp.xa, fp.o
    cnt, ent_s, ent_l, ent_c = work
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
    for r in range(nrows):
        fill[r] = cnt[r]
    for i in range(nsph):
        for dz in range(B):
            for dy in range(B):
                r = row_id[i, dz, dy]
                if r < 0:
                    continue
                pa = o[i, 0] + xa[i, dz, dy]
                ln = fp.xb[i, dz, dy] - xa[i, dz, dy] + 1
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


@jit.kernel
def _sort_row(lo, hi, ent_s, ent_l, ent_c):
    """Drop the empty entries lo..hi - 1 (intervals entirely beyond a wall along x) and sort the
    rest by start (insertion sort); returns the new end."""
    q = lo
    for p in range(lo, hi):
        if ent_l[p] > 0:
            ent_s[q] = ent_s[p]
            ent_l[q] = ent_l[p]
            ent_c[q] = ent_c[p]
            q += 1
    hi = q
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
    return hi


@jit.kernel
def _fold_periodic_row(first, nr, nx, runs):
    """The runs first..nr - 1 of a periodic row: fold those that the last run reaches past
    x = nx into it; returns the new number of runs."""
    run_row, run_x0, run_len, run_cl = runs.row, runs.x0, runs.length, runs.cl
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
    return nr


@jit.kernel
def _merge_row(r, lo, hi, work, nr, runs):
    """Merge the sorted intervals lo..hi - 1 of row r into runs from run ``nr`` on; returns the
    new number of runs."""
    cnt, ent_s, ent_l, ent_c = work
    run_row, run_x0, run_len, run_cl = runs.row, runs.x0, runs.length, runs.cl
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
    return nr + 1


@jit.kernel
def _number_slots(nr, ncl, runs):
    """Slot bases of the runs 0..nr - 1, cluster by cluster; returns the number of slots K."""
    run_len, run_base, run_cl = runs.length, runs.base, runs.cl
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
    return K


@jit.kernel
def _merge_one_row(r, lo, hi, nx, per_x, work, tmp):
    """Sort and merge the intervals lo..hi - 1 of row r into runs written from ``tmp[lo]`` on
    (a row has no more runs than intervals); returns their number."""
    cnt, ent_s, ent_l, ent_c = work
    hi = _sort_row(lo, hi, ent_s, ent_l, ent_c)
    if hi == lo:
        return 0
    nr = _merge_row(r, lo, hi, work, lo, tmp)
    if per_x:
        nr = _fold_periodic_row(lo, nr, nx, tmp)
    return nr - lo


@jit.kernel
def _copy_runs(src, dst, n, tmp, runs):
    """Runs src..src + n - 1 of ``tmp`` to dst.. of ``runs``."""
    for q in range(n):
        runs.row[dst + q] = tmp.row[src + q]
        runs.x0[dst + q] = tmp.x0[src + q]
        runs.length[dst + q] = tmp.length[src + q]
        runs.cl[dst + q] = tmp.cl[src + q]


@jit.parallel
def merge_runs(fp, nx, per_x, nrows, sph_cl, ncl, work, tmp, runs):
    """Merge the footprint intervals of all spheres into x-runs of distinct nodes, row by row
    (circularly when x is periodic), the rows in parallel. Returns (number of runs, number of
    slots K). Runs are sorted by row; ``row_first`` (nrows + 1) indexes them per row. The slots
    are numbered cluster by cluster (``sph_cl``: cluster of each sphere; a run belongs to the
    cluster of its first interval), so that the data of a cluster is contiguous. ``fp``: the
    footprints (:class:`state.Footprint`), ``work``: (cnt, ent_s, ent_l, ent_c) work arrays,
    ``tmp``: a :class:`state.Runs` of work arrays (row, x0, length, cl used) where each row is
    merged first, from its first interval on, ``runs``: the :class:`state.Runs` to fill
    (capacity nsph B^2 each). The runs do not depend on the thread count."""
    cnt = work[0]
    row_first = runs.row_first
    _bucket_intervals(fp, nx, per_x, nrows, sph_cl, work, row_first)  # row_first: fill pointers
    for r in prange(nrows):
        row_first[r] = _merge_one_row(np.int64(r), cnt[r], cnt[r + 1], nx, per_x, work, tmp)
    nr = 0
    for r in range(nrows):
        n = row_first[r]
        row_first[r] = nr
        nr += n
    row_first[nrows] = nr
    for r in prange(nrows):
        _copy_runs(cnt[r], row_first[r], row_first[r + 1] - row_first[r], tmp, runs)
    return nr, _number_slots(np.int64(nr), ncl, runs)


@jit.parallel
def fill_boxes(fp, nx, per_x, runs, dummy):
    """Slot of every node of the footprint of every sphere's box into ``fp.Tbox`` (``dummy`` for
    the nodes outside the fluid interior; the rest of the box is not used)."""
    row_id, xa, xb, o, Tbox = fp.row_id, fp.xa, fp.xb, fp.o, fp.Tbox
    run_x0, run_len, run_base, row_first = runs.x0, runs.length, runs.base, runs.row_first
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
    """Guo velocity component (j + g/2) / rho (``hg`` = g/2)."""
    return (j + hg) * inv_rho


@jit.inline
def _slot_arrays(nodes):
    """The slot moments G, velocities U and half the body force (the Guo shift g/2)."""
    g = nodes.g
    return nodes.G, nodes.U, 0.5 * g[0], 0.5 * g[1], 0.5 * g[2]


@jit.inline
def _next_x(px, nx, per_x):
    """The padded x index after ``px`` along a run (x = 1 after x = nx when x is periodic)."""
    px += 1
    if per_x and px > nx:
        px = 1
    return px


@jit.parallel
def node_state(runs, NX, nx, per_x, solid, nodes, K):
    """Per slot: zero the solid nodes' moments; U = ((j + g/2) / rho, 1 / (2 rho)) (the Guo
    velocity with the uniform body force g only; zeros at solid nodes and at the dummy slot K);
    zero the sum of the spheres' inner fractions ``A``."""
    G, U, hx, hy, hz = _slot_arrays(nodes)
    A = nodes.A
    for r in prange(runs.row.size):
        n0 = runs.row[r] * NX
        px = runs.x0[r]
        k = runs.base[r]
        for i in range(runs.length[r]):
            A[k] = 0.0
            if solid[n0 + px]:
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
            px = _next_x(px, nx, per_x)
    for c in range(4):
        G[K, c] = 0.0
        U[K, c] = 0.0
    A[K] = 0.0


@jit.parallel
def node_force(runs, NX, nx, per_x, solid, nodes, K, out):
    """The node force of the step on the slots, compact (``out``: 3 K values, component k of
    slot s at k K + s; ``Fluid.step`` reads it along the runs): F = 2 rho (u - u0), the sum of all
    spread increments (u moved by F / (2 rho)); zero at solid nodes and where no marker reached."""
    G, U, hx, hy, hz = _slot_arrays(nodes)
    for r in prange(runs.row.size):
        k = runs.base[r]
        n0 = runs.row[r] * NX
        px = runs.x0[r]
        for i in range(runs.length[r]):
            if solid[n0 + px]:
                out[k] = 0.0
                out[K + k] = 0.0
                out[2 * K + k] = 0.0
            else:
                rho = G[k, 3]
                inv = 1.0 / rho
                f2 = 2.0 * rho
                out[k] = f2 * (U[k, 0] - _velocity(G[k, 0], inv, hx))
                out[K + k] = f2 * (U[k, 1] - _velocity(G[k, 1], inv, hy))
                out[2 * K + k] = f2 * (U[k, 2] - _velocity(G[k, 2], inv, hz))
            k += 1
            px = _next_x(px, nx, per_x)
