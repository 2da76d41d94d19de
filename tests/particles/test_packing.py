"""Random initial packing: loading, no overlap with spheres, walls or the ridge (its speed:
scripts/bench_packing.py)."""
import numpy as np
import pytest

from solver.lbm import geometry
from solver.particles import interactions
from solver.particles import packing
from solver.particles import rigid
from solver.case import units


def _spheres(kind, X, Q, a):
    off, _ = rigid.shape(kind, a)
    R = rigid.quat_to_matrix(Q)
    return (X[:, None, :] + np.einsum("aij,nj->ani", R, off)).reshape(-1, 3), np.repeat(np.arange(len(X)), len(off))


@pytest.mark.parametrize("kind,phi,h", [("quadruplet", 0.093, 0.0), ("doublet", 0.062, 0.3), ("triplet", 0.15, 0.2)])
def test_packing_reaches_phi_without_overlap(kind, phi, h):
    u = units.channel_units(channel=units.Channel(h_over_H=h), resolution=units.Resolution(a=6))
    geo = geometry.channel(u)
    cg = interactions.ContactGeometry.from_lattice(geo)
    n, achieved = packing.count_for_fraction(phi, kind, 6.0, geo.fluid_count)
    assert abs(achieved - phi) < 0.01 * phi + 4 * 4.19 * 216 / geo.fluid_count
    X, Q = packing.place(kind, n, 6.0, cg, np.random.default_rng(5))
    r, agg = _spheres(kind, X, Q, 6.0)
    d = r[:, None, :] - r[None, :, :]
    d[..., 0] -= u.L * np.round(d[..., 0] / u.L)
    dist = np.sqrt((d ** 2).sum(-1))
    other = agg[:, None] != agg[None, :]
    assert dist[other].min() >= 12.0 + 0.6 - 1e-9  # 2a + clearance 0.1 a
    gaps = np.zeros((r.shape[0], interactions.N_SURF))
    interactions.wall_gaps(r, 6.0, cg.as_array(), gaps)
    assert gaps.min() >= 0.6 - 1e-9
    assert np.all((X[:, 0] >= 0) & (X[:, 0] < u.L))


def test_too_dense_is_a_clear_error():
    u = units.channel_units(resolution=units.Resolution(a=6))
    geo = geometry.channel(u)
    cg = interactions.ContactGeometry.from_lattice(geo)
    n, _ = packing.count_for_fraction(0.3, "quadruplet", 6.0, geo.fluid_count)
    with pytest.raises(packing.PackingError, match="too large to place"):
        packing.place("quadruplet", n, 6.0, cg, np.random.default_rng(1), max_trials=20000)
