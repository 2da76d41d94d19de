"""Bonds of finite strength (solver/particles/bonds.py) and the split of a rigid body into its
fragments (rigid.Agglomerates.split): rigid motion, momentum and angular momentum conserved to
round-off at the split, the failure rule per mode, and the regrouping by connected bonds."""
import numpy as np
import pytest

from solver.particles import bonds, rigid
from solver.particles.neighbours import components
from solver.run.suspension import contact_table

A, RHO = 3.0, 2.5


def _moving(kinds, seed=0, Lx=40.0):
    rng = np.random.default_rng(seed)
    n = len(kinds)
    b = rigid.Agglomerates.create(kinds, rng.uniform(5, 35, (n, 3)), rigid.random_orientation(rng, n), A, RHO, Lx=Lx,
                                  v=rng.normal(0, 0.01, (n, 3)), omega=rng.normal(0, 0.01, (n, 3)))
    return b


def _momenta(b, about):
    """Linear momentum, angular momentum about ``about`` (x unwrapped near it), kinetic energy."""
    x = b.x.copy()
    x[:, 0] -= b.Lx * np.round((x[:, 0] - about[0]) / b.Lx)
    P = (b.m[:, None] * b.v).sum(axis=0)
    L = (b.L + np.cross(x - about, b.m[:, None] * b.v)).sum(axis=0)
    return P, L, b.kinetic_energy().sum()


@pytest.mark.parametrize("kind,groups", [
    ("doublet", [[0], [1]]),
    ("triplet", [[0], [1, 2]]),
    ("quadruplet", [[1], [0, 2, 3]]),
    ("quadruplet", [[0, 2], [1, 3]]),
    ("quadruplet", [[0], [1], [2, 3]]),
])
def test_split_conserves_momentum_and_keeps_the_rigid_motion(kind, groups):
    b = _moving(["quadruplet", kind, "doublet"], seed=3)
    a = 1
    about = b.x[a].copy()
    P0, L0, E0 = _momenta(b, about)
    r0, vs0 = b.r.copy(), b.vs.copy()
    first = b.first[a]
    ids = b.split(a, [np.asarray(g) + first for g in groups])
    assert ids[0] == a and b.n == 3 + len(groups) - 1
    P1, L1, E1 = _momenta(b, about)
    scale_p = np.abs(b.m[:, None] * b.v).sum()
    assert np.allclose(P1, P0, rtol=0, atol=1e-13 * scale_p)
    assert np.allclose(L1, L0, rtol=0, atol=1e-12 * max(np.abs(L0).max(), 1e-30) + 1e-13 * scale_p * 40)
    assert E1 == pytest.approx(E0, rel=1e-12)
    # every sphere is where it was, moving as it did (the split is a rigid motion)
    d = b.r - r0
    d[:, 0] -= b.Lx * np.round(d[:, 0] / b.Lx)
    assert np.abs(d).max() < 1e-12 and np.abs(b.vs - vs0).max() < 1e-14
    # each part: its own mass, centre and principal inertia (eq. A1 for its spheres)
    for bid, g in zip(ids, groups):
        sph = b.spheres_of_body(bid)
        assert sorted(sph.tolist()) == sorted((np.asarray(g) + first).tolist())
        assert b.m[bid] == pytest.approx(len(g) * b.m0)
        assert np.abs(b.body[sph].mean(axis=0)).max() < 1e-12
        inertia = rigid.inertia_tensor(b.body[sph], b.m0, b.I0)
        assert np.allclose(inertia, np.diag(b.Ib[bid]), atol=1e-12 * inertia.max())
        assert b.kinds[bid] == rigid.FRAGMENT and b.parent[bid] == a
    # the untouched bodies are untouched
    assert b.kinds[0] == "quadruplet" and b.kinds[2] == "doublet"


def test_split_bodies_advance_as_rigid_bodies_and_checkpoint_their_structure():
    b = _moving(["quadruplet", "quadruplet"], seed=5)
    b.split(0, [[0, 2], [1, 3]])
    st = b.structure()
    F = np.zeros((b.n, 3))
    b.advance(F, F, 1.0)  # torque- and force-free: momentum kept exactly
    x, v, q, L = b.x.copy(), b.v.copy(), b.q.copy(), b.L.copy()
    c = _moving(["quadruplet", "quadruplet"], seed=5)
    c.restore_structure(st)
    c.x[:], c.v[:], c.q[:], c.L[:] = x, v, q, L
    c.update_spheres()
    assert c.n == 3 and np.array_equal(c.order, b.order) and np.array_equal(c.first, b.first)
    assert np.array_equal(c.r, b.r) and c.kinds == b.kinds


def test_parent_motion_is_the_mass_weighted_motion_of_the_parts():
    b = _moving(["triplet", "doublet"], seed=7)
    x0, v0 = b.x[0].copy(), b.v[0].copy()
    b.split(0, [[0], [1, 2]])
    x, v, w, q = b.parent_motion(2)
    assert np.allclose(x[0], x0, atol=1e-12) and np.allclose(v[0], v0, atol=1e-15)
    assert np.isnan(w[0]).all() and np.isnan(q[0]).all()
    assert np.array_equal(x[1], b.x[1]) and np.array_equal(w[1], b.omega[1])


def _loads(nc, fn=0.0, ft=0.0, m=0.0):
    nhat = np.tile([0.0, 0.0, 1.0], (nc, 1))
    Fv = np.tile([ft, 0.0, fn], (nc, 1))
    Tv = np.tile([0.0, m, 0.0], (nc, 1))
    return np.full(nc, fn), Fv, Tv, nhat


@pytest.mark.parametrize("mode,load", [("tensile", dict(fn=5.0)), ("compressive", dict(fn=-5.0)),
                                       ("tangential", dict(ft=5.0)), ("moment", dict(m=5.0))])
def test_each_limit_fails_only_above_its_strength(mode, load):
    k = bonds.MODES.index(mode)
    for strength, fails in ((4.99, True), (5.0, False), (5.01, False)):
        s = np.full(4, np.inf)
        s[k] = strength
        bd = bonds.Bonds([[0, 1], [2, 3]], [0, 1], s)
        idx, modes, loads = bd.check(*_loads(2, **load))
        assert (idx.size == 2) == fails, (mode, strength)
        if fails:
            assert (modes == k + 1).all()
            assert loads.shape == (2, 3)


def test_the_mode_is_the_limit_exceeded_most_and_broken_bonds_do_not_fail_again():
    bd = bonds.Bonds([[0, 1]], [0], [4.0, np.inf, 1.0, np.inf])
    Fn, Fv, Tv, nh = _loads(1, fn=5.0, ft=3.0)  # 5/4 tensile against 3/1 tangential
    idx, modes, _ = bd.check(Fn, Fv, Tv, nh)
    assert idx.tolist() == [0] and modes.tolist() == [3]
    bd.fail(idx, modes, np.zeros((1, 3)), 10, np.zeros((1, 3)))
    assert bd.check(Fn, Fv, Tv, nh)[0].size == 0
    assert bd.check(np.full(1, np.nan), Fv * np.nan, Tv * np.nan, nh)[0].size == 0


def test_regroup_splits_by_the_intact_bonds_only():
    b = _moving(["quadruplet"], seed=1)
    cagg, pairs = contact_table(b)
    bd = bonds.Bonds(pairs, cagg, [1.0, np.inf, np.inf, np.inf])
    # tetrahedron bonds (0,1) (0,2) (0,3) (1,2) (1,3) (2,3): cut one, it stays one body with five
    bd.fail(np.array([0]), np.array([1], np.int8), np.zeros((1, 3)), 1, np.zeros((1, 3)))
    assert bd.regroup(b, [0]) == 0 and b.n == 1 and b.kinds[0] == rigid.FRAGMENT
    # cut the other two of sphere 0: it leaves as a single sphere
    bd.fail(np.array([1, 2]), np.array([1, 1], np.int8), np.zeros((2, 3)), 2, np.zeros((2, 3)))
    assert bd.regroup(b, [1, 2]) == 1 and b.n == 2
    assert sorted(len(b.spheres_of_body(k)) for k in range(2)) == [1, 3]
    assert bd.fragment_sizes(b).tolist() == [1, 0, 1, 0]
    edges, rows = bd.graph_of(b.spheres_of_body(int(b.agg[1])))
    assert rows.tolist() == [3, 4, 5] and edges.shape == (3, 2)


def test_components():
    parts = components(4, np.array([[0, 2], [1, 3]]))
    assert [p.tolist() for p in parts] == [[0, 2], [1, 3]]
    assert [p.tolist() for p in components(3, np.zeros((0, 2), int))] == [[0], [1], [2]]


def test_the_coupling_of_a_broken_agglomerate_does_not_depend_on_how_its_parts_are_numbered():
    """One implicit IBM step of a quadruplet broken into two doublets whose spheres are not
    consecutive ({0, 2} and {1, 3}): numbering the parts the other way round (which body index
    each gets) gives the same sphere loads to round-off."""
    from solver.ibm.ibm import IBM
    from tests.ibm.test_ibm import _scene_bodies, _scene_fluids

    out = []
    for groups in ([[0, 2], [1, 3]], [[1, 3], [0, 2]]):
        (fl,) = _scene_fluids((True, False, False), None, n=1)
        b = _scene_bodies(2.5)
        b.split(0, groups)
        Fh, Th = IBM(fl, 2.5).forces_for(b)
        out.append((Fh, Th))
    scale = np.abs(out[0][0]).max()
    assert scale > 0
    assert np.abs(out[0][0] - out[1][0]).max() < 1e-12 * scale
    assert np.abs(out[0][1] - out[1][1]).max() < 1e-12 * np.abs(out[0][1]).max()
