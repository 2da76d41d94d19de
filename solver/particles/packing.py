"""Random initial packing of agglomerates: positions and orientations without overlap.

Random sequential addition: each agglomerate gets a uniformly random orientation and centre; it is
kept when every sphere clears the walls and the ridge, and every sphere of the agglomerates placed
before it, by at least ``clearance``. Sphere-sphere checks use the one pair search
(``neighbours.unique_pairs``, nearest image on periodic axes) over the placed spheres and the
candidate, after a box cull of the placed spheres (those within reach of the candidate's centre along
every axis, a vectorised O(N) mask); only pairs of a placed and a candidate sphere count.
"""
import math

import numpy as np

from . import rigid
from .neighbours import minimum_image, unique_pairs
from .surfaces import N_SURF, wall_gaps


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
    ``surfaces.ContactGeometry`` ``geometry``. Raises PackingError when they do not fit."""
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
    per = periodic.astype(np.int64)
    reach = np.sqrt((offsets ** 2).sum(axis=1)).max() + d_min + 1e-9 * a
    pos_all = np.zeros((n * n_per, 3))
    X = np.zeros((n, 3))
    Q = np.zeros((n, 4))
    gaps = np.zeros((n_per, N_SURF))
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
        wall_gaps(r, a, geom, gaps)
        if gaps.min() < clearance:
            continue
        k = placed * n_per
        near = pos_all[:k][_within_box(pos_all[:k], x, reach, L, periodic)]
        close = unique_pairs(np.concatenate((near, r)), d_min, L, per)
        if np.any((close[:, 0] < near.shape[0]) & (close[:, 1] >= near.shape[0])):
            continue
        pos_all[k:k + n_per] = r
        X[placed], Q[placed] = x, q
        placed += 1
    if periodic[0]:
        X[:, 0] %= L[0]
    return X, Q


def _within_box(pos, x, reach, L, periodic):
    """Mask of the spheres of ``pos`` within ``reach`` of ``x`` along every axis (minimum image):
    the only placed spheres that can lie within d_min of a sphere of the candidate centred at x."""
    mask = np.ones(pos.shape[0], bool)
    for ax in range(3):
        mask &= np.abs(minimum_image(pos[:, ax] - x[ax], L[ax], bool(periodic[ax]))) < reach
    return mask
