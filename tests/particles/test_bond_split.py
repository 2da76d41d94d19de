"""Per-bond split of the contact loads of any connected bond graph of 1-4 spheres
(``contacts.GraphSplitter``), the intact doublet, triplet and quadruplet among them."""
import itertools
import zlib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from solver.particles.contacts import (BEND, BRIDGE, CYCLE_FULL, FORCE, GraphSplitter, graph_splitter,
                                       splitter)
from solver.particles.rigid import quat_to_matrix, random_orientation, shape

A = 1.7
NQ = 5
RTOL = 1e-10  # round-off: float64 on O(1) loads, pseudo-inverses of O(1) matrices


def _connected(n, edges):
    seen, stack = {0}, [0]
    while stack:
        v = stack.pop()
        for i, j in edges:
            for p, r in ((i, j), (j, i)):
                if p == v and r not in seen:
                    seen.add(r)
                    stack.append(r)
    return len(seen) == n


def _graphs():
    """Every connected graph on 2, 3 or 4 spheres of the tetrahedron (all subsets, all bond sets)."""
    d, _ = shape("quadruplet", A)
    out = []
    for n in (2, 3, 4):
        for sub in itertools.combinations(range(4), n):
            pairs = list(itertools.combinations(range(n), 2))
            for m in range(n - 1, len(pairs) + 1):
                for es in itertools.combinations(pairs, m):
                    if _connected(n, es):
                        out.append((d[list(sub)], np.array(es, dtype=np.int64), f"{sub}{list(es)}"))
    return out


GRAPHS = _graphs()


def _equilibrium(rng, pos, N):
    """Random per-sphere loads (N, n, 3), projected onto zero net force and moment about 0.

    ``pos`` (N, n, 3) world sphere centres. Least-squares projection with torques scaled by 1/A.
    """
    n = pos.shape[1]
    F = rng.normal(size=(N, n, 3))
    T = A * rng.normal(size=(N, n, 3))
    for a in range(N):
        E = np.zeros((6, 6 * n))  # [net F; net moment / A] of [F; T / A]
        for k in range(n):
            E[0:3, 3 * k:3 * k + 3] = np.eye(3)
            x = pos[a, k] / A
            E[3:6, 3 * k:3 * k + 3] = np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]],
                                                [-x[1], x[0], 0]])
            E[3:6, 3 * n + 3 * k:3 * n + 3 * k + 3] = np.eye(3)
        b = np.concatenate([F[a].ravel(), T[a].ravel() / A])
        b -= E.T @ np.linalg.solve(E @ E.T, E @ b)
        F[a] = b[:3 * n].reshape(n, 3)
        T[a] = A * b[3 * n:].reshape(n, 3)
    return F, T


def _setup(rng, offsets, N=NQ):
    q = random_orientation(rng, N)
    R = quat_to_matrix(q)
    x0 = rng.normal(size=(N, 1, 3)) * 10 * A
    pos = x0 + np.einsum("aij,kj->aki", R, offsets)
    Fc, Tc = _equilibrium(rng, pos, N)
    return q, pos, Fc, Tc


def _recombine(pairs, a, nhat, force, torque, n):
    """Independent loop: F_c,i = sum_j f_ij, T_c,i = sum_j [t_ij + a n_ij x f_ij]."""
    N = force.shape[0]
    Fc = np.zeros((N, n, 3))
    Tc = np.zeros((N, n, 3))
    for c, (i, j) in enumerate(pairs):
        for s in range(N):
            m = a * np.cross(nhat[s, c], force[s, c])
            Fc[s, i] += force[s, c]
            Fc[s, j] -= force[s, c]
            Tc[s, i] += torque[s, c] + m
            Tc[s, j] += m - torque[s, c]
    return Fc, Tc


# ------------------------------------------------------------------- 1. intact shapes
@pytest.mark.parametrize("kind", ["doublet", "triplet", "quadruplet"])
def test_intact_shapes_get_the_closure_of_the_seed(kind):
    """The intact shapes' splitter (``splitter(kind, a)``) has the Appendix's unknowns: the doublet a
    full force and couple, the triplet a force and the in-plane bending couple N x n_ij per bond,
    the quadruplet forces only; a graph of the same shape about any origin splits alike."""
    rng = np.random.default_rng(11)
    d, pairs = shape(kind, A)
    cs = splitter(kind, A)
    g = GraphSplitter((d + rng.normal(size=3)) / A, pairs, A)  # any origin
    assert g.rank == cs.rank == 6 * g.n - 6
    expect = {"doublet": [BRIDGE], "triplet": [BEND] * 3, "quadruplet": [FORCE] * 6}[kind]
    assert g.closure == cs.closure == expect
    for c, (i, j) in enumerate(pairs):
        B = cs.couple_basis[c]
        if kind == "doublet":
            assert_allclose(B, np.eye(3), atol=0)
        elif kind == "triplet":
            N = np.cross(d[1] - d[0], d[2] - d[0])
            b = np.cross(N / np.linalg.norm(N), (d[j] - d[i]) / (2 * A))
            assert_allclose(np.abs(B[:, 0] @ b) / np.linalg.norm(b), 1.0, atol=1e-14)
        else:
            assert B.shape == (3, 0)
    q, _, Fc, Tc = _setup(rng, d, 20)
    r1, r2 = g.split(q, Fc, Tc), cs.split(q, Fc, Tc)
    for f in ("force", "torque", "normal", "nhat"):
        assert_allclose(getattr(r1, f), getattr(r2, f), rtol=0, atol=RTOL * A, err_msg=f)
    assert_allclose(r1.residual, 0.0, atol=RTOL)
    # also from per-contact loads recombined (another equilibrium generator)
    f0 = rng.normal(size=(20, cs.nc, 3))
    t0 = A * rng.normal(size=(20, cs.nc, 3))
    Fc2, Tc2 = cs.recombine(q, f0, t0)
    r1, r2 = g.split(q, Fc2, Tc2), cs.split(q, Fc2, Tc2)
    for f in ("force", "torque", "normal"):
        assert_allclose(getattr(r1, f), getattr(r2, f), rtol=0, atol=RTOL * A, err_msg=f)


def test_doublet_operator_reads_sphere_0():
    """The tree operator (cut statics) of the doublet is the Appendix's left inverse, exactly:
    f_01 = F_c,0 and t_01 / a = T_c,0 / a - n_01 x F_c,0, even off equilibrium."""
    g = splitter("doublet", A)
    n01 = g.nhat[0]
    S = np.zeros((6, 12))
    S[0:3, 0:3] = np.eye(3)
    S[3:6, 6:9] = np.eye(3)
    S[3:6, 0:3] = -np.array([[0.0, -n01[2], n01[1]], [n01[2], 0.0, -n01[0]], [-n01[1], n01[0], 0.0]])
    assert np.array_equal(g.S, S)


# ------------------------------------------------------------------- 2. every connected graph
def test_graph_enumeration_and_ranks():
    counts = {}
    for d, bonds, _ in GRAPHS:
        g = graph_splitter(d / A, bonds, A)
        assert g.rank == 6 * g.n - 6
        key = (g.n, g.nc)
        counts[key] = counts.get(key, 0) + 1
        nu = g.A.shape[1]
        if g.bridge.all():
            assert nu == 6 * g.nc == 6 * (g.n - 1)
        if g.n == 4 and g.nc == 4 and not g.bridge.any():  # the skew 4-cycle: escalated
            assert g.closure == [CYCLE_FULL] * 4 and nu == 24
        if g.n == 4 and g.nc == 5:  # two triangles: the shared bond bends both ways
            assert sorted(g.ncouple) == [1, 1, 1, 1, 2] and nu == 21
    # connected spanning graphs: K2 1; K3 3 + 1; K4 16 + 12 + 3 + 6 + 1 = 38
    assert counts == {(2, 1): 6, (3, 2): 4 * 3, (3, 3): 4,
                      (4, 3): 16, (4, 4): 15, (4, 5): 6, (4, 6): 1}


@pytest.mark.parametrize("d,bonds,name", GRAPHS, ids=[g[2] for g in GRAPHS])
def test_every_graph_balances_and_recombines(d, bonds, name):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    g = graph_splitter(d / A, bonds, A)
    q, _, Fc, Tc = _setup(rng, d)
    r = g.split(q, Fc, Tc)
    scale = np.abs(Fc).max() + np.abs(Tc).max() / A
    assert_allclose(r.residual, 0.0, atol=RTOL * scale)
    F2, T2 = _recombine(bonds, A, r.nhat, r.force, r.torque, g.n)
    assert_allclose(F2, Fc, rtol=0, atol=RTOL * scale)
    assert_allclose(T2, Tc, rtol=0, atol=RTOL * scale * A)
    F3, T3 = g.recombine(q, r.force, r.torque)
    assert_allclose(F3, F2, atol=1e-12 * scale)
    assert_allclose(T3, T2, atol=1e-12 * scale * A)
    # couples only along the chosen directions; normal and nhat consistent
    R = quat_to_matrix(q)
    tb = np.einsum("aji,acj->aci", R, r.torque)
    for c in range(g.nc):
        B = g.couple_basis[c]
        P = B @ np.linalg.pinv(B) if B.shape[1] else np.zeros((3, 3))  # projector on span(B)
        assert_allclose(tb[:, c] @ (np.eye(3) - P).T, 0.0, atol=RTOL * scale * A)
    assert_allclose(r.normal, np.einsum("aci,aci->ac", r.force, r.nhat), atol=1e-13 * scale)
    # a non-equilibrium load leaves a residual (the check is able to fail)
    bad = g.split(q, Fc + 0.1, Tc)
    assert np.all(bad.residual > 1e-3)


def test_bond_order_and_direction_are_conventions():
    """Reversing a bond flips its force, couple and nhat, keeps its normal; reordering permutes."""
    rng = np.random.default_rng(5)
    d, _ = shape("quadruplet", A)
    bonds = np.array([[0, 1], [1, 2], [2, 0], [2, 3], [3, 1]])
    q, _, Fc, Tc = _setup(rng, d)
    r = GraphSplitter(d / A, bonds, A).split(q, Fc, Tc)
    perm = [3, 0, 4, 2, 1]
    b2 = bonds[perm].copy()
    b2[1] = b2[1][::-1]
    r2 = GraphSplitter(d / A, b2, A).split(q, Fc, Tc)
    sign = np.ones(5)
    sign[1] = -1
    assert_allclose(r2.force, r.force[:, perm] * sign[:, None], atol=RTOL * 10)
    assert_allclose(r2.torque, r.torque[:, perm] * sign[:, None], atol=RTOL * 10 * A)
    assert_allclose(r2.normal, r.normal[:, perm], atol=RTOL * 10)


# ------------------------------------------------------------------- 3. bridges are exact
WITH_BRIDGE = [g for g in GRAPHS if graph_splitter(g[0] / A, g[1], A).bridge.any()]


def test_bridges_found():
    """Bridges: all bonds of trees (3 + 12 + 16 graphs) and the pendant of a triangle (12)."""
    assert len(WITH_BRIDGE) == 6 + 12 + 16 + 12
    for d, bonds, _ in GRAPHS:
        g = graph_splitter(d / A, bonds, A)
        assert g.bridge.sum() == (g.nc if g.nc == g.n - 1 else (1 if g.nc == 4 and g.bridge.any()
                                                                else 0))


@pytest.mark.parametrize("d,bonds,name", WITH_BRIDGE, ids=[g[2] for g in WITH_BRIDGE])
def test_bridge_loads_are_cut_statics(d, bonds, name):
    g = graph_splitter(d / A, bonds, A)
    rng = np.random.default_rng(zlib.crc32((name + "cut").encode()))
    q, pos, Fc, Tc = _setup(rng, d)
    r = g.split(q, Fc, Tc)
    scale = np.abs(Fc).max() + np.abs(Tc).max() / A
    p = rng.normal(size=(NQ, 3)) * 5 * A  # any reference point
    for c in np.flatnonzero(g.bridge):
        i, j = bonds[c]
        side = [k for k in range(g.n) if _connected_to(bonds, c, i, k)]
        assert sorted(side) == g.sides[c] and j not in side
        cp = pos[:, i] + A * r.nhat[:, c]
        assert_allclose(np.linalg.norm(cp - pos[:, j], axis=1), A, rtol=1e-12)
        f = Fc[:, side].sum(axis=1)
        M = (Tc[:, side] + np.cross(pos[:, side] - p[:, None], Fc[:, side])).sum(axis=1)
        assert_allclose(r.force[:, c], f, rtol=0, atol=RTOL * scale)
        assert_allclose(r.torque[:, c] + np.cross(cp - p, r.force[:, c]), M,
                        rtol=0, atol=RTOL * scale * 10 * A)


def _connected_to(bonds, cut, i, k):
    """Whether sphere k is reached from sphere i without bond ``cut``."""
    es = [tuple(b) for c, b in enumerate(bonds) if c != cut]
    seen, stack = {i}, [i]
    while stack:
        v = stack.pop()
        for a, b in es:
            for s, t in ((a, b), (b, a)):
                if s == v and t not in seen:
                    seen.add(t)
                    stack.append(t)
    return k in seen


# ------------------------------------------------------------------- 4. edge cases
def test_disconnected_graph_raises():
    d, _ = shape("quadruplet", A)
    with pytest.raises(ValueError, match="not connected"):
        GraphSplitter(d / A, [(0, 1), (2, 3)], A)
    with pytest.raises(ValueError, match="not connected"):
        GraphSplitter(d[:2] / A, np.zeros((0, 2), dtype=np.int64), A)
    with pytest.raises(ValueError):
        GraphSplitter(d[:2] * 2 / A, [(0, 1)], A)  # not touching


def test_single_sphere_is_empty():
    rng = np.random.default_rng(3)
    g = GraphSplitter(np.zeros((1, 3)), np.zeros((0, 2), dtype=np.int64), A)
    assert (g.n, g.nc, g.rank) == (1, 0, 0)
    assert g.A.shape == (6, 0) and g.S.shape == (0, 6)
    q = random_orientation(rng, 4)
    r = g.split(q, np.zeros((4, 1, 3)), np.zeros((4, 1, 3)))
    assert r.force.shape == (4, 0, 3) and r.torque.shape == (4, 0, 3)
    assert r.normal.shape == (4, 0) and r.nhat.shape == (4, 0, 3)
    assert_allclose(r.residual, 0.0)


def test_cache_is_keyed_by_the_exact_geometry():
    """A splitter depends on its own offsets only: a graph of nearly the same shape gets its own,
    so the splitters of a run do not depend on which graph came first (bitwise resume)."""
    d, pairs = shape("triplet", A)
    g = graph_splitter(d / A, pairs, A)
    assert graph_splitter((d / A).copy(), [tuple(p) for p in pairs], A) is g
    near = graph_splitter(d / A + 1e-15, pairs, A)
    assert near is not g and np.array_equal(near.S, GraphSplitter(d / A + 1e-15, pairs, A).S)
    assert graph_splitter(d / A, pairs, 2 * A) is not g
    assert graph_splitter(d / A, pairs[[1, 0, 2]], A) is not g
    assert splitter("triplet", A) is splitter("triplet", A)
