"""Verlet lists of the short-range interactions: the pairs of spheres of different agglomerates
within the list radius ``r_list = 2a + cut-off gap + skin`` (from the one pair search,
``neighbours.unique_pairs``), the spheres within ``a + wall cut-off gap + skin`` of a surface, and
the displacement since the last build that tells when to rebuild them (half the skin)."""
import numpy as np

from .. import jit
from .neighbours import minimum_image, unique_pairs
from .surfaces import GEOM_LX, GEOM_PX, N_SURF, surface_gap


@jit.kernel
def _cell_rank(c_i, c_j, nc, periodic):
    """Position of cell c_j among the distinct cells c_i - 1, c_i, c_i + 1 along one axis (wrapped
    on a periodic axis, clipped on a walled one), in that order."""
    m = 0
    seen0 = -1
    seen1 = -1
    for off in (-1, 0, 1):
        cc = c_i + off
        if periodic:
            cc = cc % nc
        elif cc < 0 or cc >= nc:
            continue
        if cc == seen0 or cc == seen1:
            continue
        if cc == c_j:
            return m
        if m == 0:
            seen0 = cc
        else:
            seen1 = cc
        m += 1
    return m


@jit.kernel
def _sweep_order(pos, geom, r_list, pairs):
    """Sort key of each pair (i, j) in the order of a cell-list sweep: i ascending, then the cell of
    j among the 27 cells around that of i (z, then y, then x: -1, 0, +1), then j descending, with
    cells no smaller than r_list. The pair list keeps this order because the Gauss-Seidel sweep of
    the implicit lubrication visits the links in list order."""
    n = pos.shape[0]
    nc = np.empty(3, np.int64)
    for d in range(3):
        nc[d] = max(1, int(geom[GEOM_LX + d] // r_list))
    cell = np.empty((n, 3), np.int64)
    for i in range(n):
        for d in range(3):
            L = geom[GEOM_LX + d]
            p = pos[i, d]
            if geom[GEOM_PX + d] != 0.0:
                p -= L * np.floor(p / L)
            cell[i, d] = min(max(int(p * nc[d] / L), 0), nc[d] - 1)
    key = np.empty(pairs.shape[0], np.int64)
    for q in range(pairs.shape[0]):
        i = pairs[q, 0]
        j = pairs[q, 1]
        rank = 0
        for d in range(2, -1, -1):
            rank = 3 * rank + _cell_rank(cell[i, d], cell[j, d], nc[d], geom[GEOM_PX + d] != 0.0)
        key[q] = (i * 27 + rank) * n + (n - 1 - j)
    return key


@jit.kernel
def build_pair_list(pos, agg, geom, r_list):
    """Pairs (i, j), i < j, of spheres of different agglomerates with centre distance below r_list
    (minimum image on periodic axes), from ``neighbours.unique_pairs``, in cell-sweep order
    (:func:`_sweep_order`). Returns an (npairs, 2) int64 array."""
    per = np.empty(3, np.int64)  # int64 like every other caller's: unique_pairs is compiled once
    for d in range(3):
        per[d] = 1 if geom[GEOM_PX + d] != 0.0 else 0
    cand = unique_pairs(pos, r_list, geom[GEOM_LX:GEOM_LX + 3], per)
    keep = np.empty(cand.shape[0], np.bool_)
    count = 0
    for p in range(cand.shape[0]):
        keep[p] = agg[cand[p, 0]] != agg[cand[p, 1]]
        if keep[p]:
            count += 1
    pairs = np.empty((count, 2), np.int64)
    m = 0
    for p in range(cand.shape[0]):
        if keep[p]:
            pairs[m, 0] = cand[p, 0]
            pairs[m, 1] = cand[p, 1]
            m += 1
    order = np.argsort(_sweep_order(pos, geom, r_list, pairs))
    out = np.empty((count, 2), np.int64)
    for m in range(count):
        out[m, 0] = pairs[order[m], 0]
        out[m, 1] = pairs[order[m], 1]
    return out


@jit.kernel
def build_wall_list(pos, a, geom, gap_list):
    """Indices (int64) of the spheres whose gap to some surface is <= gap_list."""
    n = pos.shape[0]
    keep = np.zeros(n, np.bool_)
    count = 0
    for i in range(n):
        for q in range(N_SURF):
            ok, s, _, _, _ = surface_gap(pos[i, 0], pos[i, 1], pos[i, 2], a, geom, q)
            if ok and s <= gap_list:
                keep[i] = True
        if keep[i]:
            count += 1
    out = np.empty(count, np.int64)
    m = 0
    for i in range(n):
        if keep[i]:
            out[m] = i
            m += 1
    return out


@jit.kernel
def max_displacement2(pos, pos_ref, geom):
    """Largest squared displacement (minimum image) of any sphere since pos_ref."""
    best = 0.0
    for i in range(pos.shape[0]):
        r2 = 0.0
        for d in range(3):
            dd = minimum_image(pos[i, d] - pos_ref[i, d], geom[GEOM_LX + d], geom[GEOM_PX + d] != 0.0)
            r2 += dd * dd
        if r2 > best:
            best = r2
    return best
