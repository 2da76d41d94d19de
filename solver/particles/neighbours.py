"""Neighbours of spheres: the one pair search, the one minimum-image rule and the one union-find
(clusters of spheres, the connected parts of a bond graph). Plain numba functions on arrays, shared by the immersed boundaries
(stencil clusters), the interactions (lubrication and contact pair lists) and the packing."""
import math

import numpy as np

from .. import jit


@jit.kernel
def minimum_image(d, L, periodic):
    """Minimum-image component of a separation along one axis of period L."""
    if periodic:
        return d - L * np.floor(d / L + 0.5)
    return d


@jit.kernel
def pair_list(c, cut, dims, periodic, all_images, pi, pj, ps):
    """Ordered sphere pairs (i, j, image shift s) with |c_j + s - c_i| < cut, both directions
    (and a sphere with its own images when ``all_images``: a periodic box shorter than 2 cut,
    where the three nearest images along each periodic axis are tried). Without ``all_images``
    the nearest image is taken and the spheres are swept in order of x. Returns the number of
    pairs, or minus the number needed when the output arrays are too short."""
    n = c.shape[0]
    cap = pi.size
    cut2 = cut * cut
    cnt = 0
    if all_images:
        for i in range(n):
            for j in range(n):
                b = np.zeros(3)
                for k in range(3):
                    if periodic[k] != 0:
                        b[k] = -float(dims[k]) * math.floor((c[j, k] - c[i, k]) / dims[k] + 0.5)
                for ix in range(-1, 2):
                    if ix != 0 and periodic[0] == 0:
                        continue
                    for iy in range(-1, 2):
                        if iy != 0 and periodic[1] == 0:
                            continue
                        for iz in range(-1, 2):
                            if iz != 0 and periodic[2] == 0:
                                continue
                            s0 = b[0] + ix * float(dims[0])
                            s1 = b[1] + iy * float(dims[1])
                            s2 = b[2] + iz * float(dims[2])
                            if j == i and s0 == 0.0 and s1 == 0.0 and s2 == 0.0:
                                continue
                            d0 = c[j, 0] + s0 - c[i, 0]
                            d1 = c[j, 1] + s1 - c[i, 1]
                            d2 = c[j, 2] + s2 - c[i, 2]
                            if d0 * d0 + d1 * d1 + d2 * d2 < cut2:
                                if cnt < cap:
                                    pi[cnt] = i
                                    pj[cnt] = j
                                    ps[cnt, 0] = int(s0)
                                    ps[cnt, 1] = int(s1)
                                    ps[cnt, 2] = int(s2)
                                cnt += 1
        return cnt if cnt <= cap else -cnt
    L = float(dims[0])
    xs = np.empty(n)
    for i in range(n):
        xs[i] = c[i, 0] - L * math.floor(c[i, 0] / L) if periodic[0] != 0 else c[i, 0]
    order = np.argsort(xs)
    for ii in range(n):
        i = order[ii]
        for step in range(1, n):
            jj = ii + step
            wrapped = False
            if jj >= n:
                if periodic[0] == 0:
                    break
                jj -= n
                wrapped = True
            j = order[jj]
            dx = xs[j] - xs[i] + (L if wrapped else 0.0)
            if dx >= cut:
                break
            d2 = 0.0
            s0 = 0
            s1 = 0
            s2 = 0
            for k in range(3):
                d = c[j, k] - c[i, k]
                sk = 0.0
                if periodic[k] != 0:
                    sk = -dims[k] * math.floor(d / dims[k] + 0.5)
                d += sk
                d2 += d * d
                if k == 0:
                    s0 = int(sk)
                elif k == 1:
                    s1 = int(sk)
                else:
                    s2 = int(sk)
            if d2 < cut2:
                if cnt + 1 < cap:
                    pi[cnt] = i
                    pj[cnt] = j
                    pi[cnt + 1] = j
                    pj[cnt + 1] = i
                    ps[cnt, 0], ps[cnt, 1], ps[cnt, 2] = s0, s1, s2
                    ps[cnt + 1, 0], ps[cnt + 1, 1], ps[cnt + 1, 2] = -s0, -s1, -s2
                cnt += 2
    return cnt if cnt <= cap else -cnt


@jit.kernel
def find_root(parent, a):
    """Root of ``a`` in the union-find forest ``parent`` (with path halving)."""
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@jit.inline
def union(parent, a, b):
    """Join the union-find sets of ``a`` and ``b`` (the smaller root becomes the root)."""
    ra, rb = find_root(parent, a), find_root(parent, b)
    if ra != rb:
        parent[max(ra, rb)] = min(ra, rb)


@jit.kernel
def component_labels(parent, label):
    """Number the union-find sets of ``parent`` in order of their first element: label[i] the
    set of element i; returns the number of sets."""
    n = parent.size
    ncl = 0
    root_label = np.full(n, -1)
    for i in range(n):
        r = find_root(parent, i)
        if root_label[r] < 0:
            root_label[r] = ncl
            ncl += 1
        label[i] = root_label[r]
    return ncl


@jit.kernel
def _label_graph(n, edges, label):
    parent = np.arange(n)
    for e in range(edges.shape[0]):
        union(parent, edges[e, 0], edges[e, 1])
    return component_labels(parent, label)


def components(n, edges):
    """Connected components of the graph on nodes 0..n-1 with ``edges`` (k, 2): a list of index
    arrays, each ascending, ordered by their smallest node (the union-find above)."""
    label = np.empty(n, dtype=np.int64)
    ncl = _label_graph(n, np.ascontiguousarray(np.asarray(edges, dtype=np.int64).reshape(-1, 2)), label)
    return [np.flatnonzero(label == k) for k in range(ncl)]


@jit.kernel
def unique_pairs(c, cut, dims, periodic):
    """Pairs (i, j), i < j, of spheres whose nearest-image centre distance is below ``cut``, one row
    per pair, sorted by (i, j): :func:`pair_list` (nearest image) without the mirrored rows and the
    image shifts. Periodic lengths along ``periodic`` axes must exceed 2 cut. (npairs, 2) int64."""
    n = c.shape[0]
    cap = 8 * n + 16
    while True:
        pi = np.empty(cap, np.int64)
        pj = np.empty(cap, np.int64)
        ps = np.empty((cap, 3), np.int64)
        cnt = pair_list(c, cut, dims, periodic, n < 0, pi, pj, ps)  # no images (a runtime False: one compile)
        if cnt >= 0:
            break
        cap = -cnt
    keys = np.empty(cnt, np.int64)
    m = 0
    for q in range(cnt):
        if pi[q] < pj[q]:
            keys[m] = pi[q] * n + pj[q]
            m += 1
    keys = np.sort(keys[:m])
    out = np.empty((m, 2), np.int64)
    u = 0
    for q in range(m):
        if q == 0 or keys[q] != keys[q - 1]:
            out[u, 0] = keys[q] // n
            out[u, 1] = keys[q] % n
            u += 1
    return out[:u]
