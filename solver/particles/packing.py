"""Random initial packing of agglomerates: positions and orientations without overlap.

Random sequential addition: each agglomerate gets a uniformly random orientation and centre; it is
kept when every sphere clears the walls and the ridge, and every sphere of the agglomerates placed
before it, by at least ``clearance``. Sphere-sphere checks use a uniform grid of buckets (periodic
in x), so one trial costs O(1).
"""
import math

import numpy as np

from . import interactions
from . import rigid


class PackingError(ValueError):
    """The requested loading cannot be placed."""


def count_for_fraction(phi, kind, a, fluid_volume):
    """Number of agglomerates whose spheres fill ``phi`` of ``fluid_volume``, and the fraction
    achieved with that whole number."""
    n_per = rigid.NSPHERES[kind]
    v_sphere = 4.0 / 3.0 * math.pi * a ** 3
    n = int(round(phi * fluid_volume / (v_sphere * n_per)))
    return n, n * n_per * v_sphere / fluid_volume


def place(kind, n, a, geometry, rng, clearance=None, max_trials=None):
    """Centres (n, 3) and unit quaternions (n, 4) of ``n`` agglomerates of ``kind`` in the
    ``interactions.ContactGeometry`` ``geometry``. Raises PackingError when they do not fit."""
    offsets, _ = rigid.shape(kind, a)
    n_per = offsets.shape[0]
    clearance = 0.1 * a if clearance is None else clearance
    max_trials = max_trials or 300 * max(n, 1) + 10000
    geom = geometry.as_array()
    L = np.array([geometry.Lx, geometry.Ly, geometry.Lz])
    periodic = np.array(geometry.periodic)
    lo = np.where(periodic, 0.0, a)
    hi = np.where(periodic, L, L - a)
    d_min = 2 * a + clearance
    nc = np.maximum(1, (L // d_min).astype(int))
    cell = L / nc  # >= d_min: neighbours lie in the 27 surrounding buckets
    buckets = {}
    pos_all = np.zeros((n * n_per, 3))
    X = np.zeros((n, 3))
    Q = np.zeros((n, 4))
    gaps = np.zeros((n_per, interactions.N_SURF))
    placed = trials = 0
    while placed < n:
        if trials >= max_trials:
            raise PackingError(
                f"phi too large to place: {placed} of {n} {kind}s placed after {trials} random trials; "
                f"lower phi")
        trials += 1
        q = rigid.random_orientation(rng)
        x = lo + (hi - lo) * rng.random(3)
        r = x + offsets @ rigid.quat_to_matrix(q).T
        if periodic[0]:
            r[:, 0] %= L[0]
        interactions.wall_gaps(r, a, geom, gaps)
        if gaps.min() < clearance:
            continue
        cells = np.floor(r / cell).astype(int)
        cells = np.where(periodic, cells % nc, np.clip(cells, 0, nc - 1))
        ok = True
        for i in range(n_per):
            for key in _neighbours(cells[i], nc, periodic):
                for j in buckets.get(key, ()):
                    dv = pos_all[j] - r[i]
                    dv = np.where(periodic, dv - L * np.round(dv / L), dv)
                    if dv @ dv < d_min * d_min:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if not ok:
            continue
        for i in range(n_per):
            k = placed * n_per + i
            pos_all[k] = r[i]
            buckets.setdefault(tuple(cells[i]), []).append(k)
        X[placed], Q[placed] = x, q
        placed += 1
    if periodic[0]:
        X[:, 0] %= L[0]
    return X, Q


def _neighbours(c, nc, periodic):
    out = set()
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                k = [c[0] + dx, c[1] + dy, c[2] + dz]
                skip = False
                for ax in range(3):
                    if periodic[ax]:
                        k[ax] %= nc[ax]
                    elif not 0 <= k[ax] < nc[ax]:
                        skip = True
                if not skip:
                    out.add(tuple(k))
    return out
