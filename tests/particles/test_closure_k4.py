"""The closure after a failure (issue 29): a tetrahedron one bond short (K4 minus one bond).

The intact tetrahedron carries forces only (the quadruplet's closure of the Appendix of the seed,
determinate: 18 unknowns, rank 18). One bond short, ``contacts.GraphSplitter`` gives its five
bonds a force and in-plane bending couples (21 unknowns, rank 18) and solves by the
minimum-norm pseudo-inverse (the closure before), which spreads the load over forces and couples alike. The
continuous alternative ("couples last") gives the couples only what the five bond forces cannot
carry: the limit of a weighted minimum norm as the weight of the couples grows,

    t = pinv(P A_t) P b,   f = pinv(A_f) (b - A_t t),   P = 1 - A_f pinv(A_f).

The measure of continuity: loads built from five bond forces with the sixth bond unloaded (so
its failure should change nothing). The couples-last closure returns the five forces to
round-off; the minimum-norm split moves the largest normal force of the five by a median 26 %
(95th percentile 71 %) of it: a jump that comes from the change of assumption alone, and that
can fail a second bond in the step after the first (a cascade that is not physics). With the
failed bond loaded (generic loads), both closures move the remaining normal forces by a
median of about 60 % of the largest: the redistribution of the failed bond's load, which is
physics, and for the couples-last closure exactly the response of the five bonds to that load.
docs/notes/2026-12-24-closure.md records the numbers and the choice."""
import numpy as np
import pytest

from solver.particles import rigid
from solver.particles.contacts import GraphSplitter

FAILED = 5  # bond (2, 3) of the tetrahedron's six


def _graphs():
    d, pairs = rigid.shape("quadruplet", 1.0)
    pairs = np.asarray(pairs)
    keep = [k for k in range(len(pairs)) if k != FAILED]
    return (GraphSplitter(d, pairs, 1.0), GraphSplitter(d, pairs[keep], 1.0), keep)


def couples_last(sp, b):
    """The continuous closure of a bond graph ``sp`` for the scaled loads ``b`` (6n,), written out
    here independently of ``GraphSplitter``: forces by the pseudo-inverse of their columns,
    couples only for the part of b outside their range."""
    nf = 3 * sp.nc
    Af, At = sp.A[:, :nf], sp.A[:, nf:]
    P = np.eye(Af.shape[0]) - Af @ np.linalg.pinv(Af)
    t = np.linalg.pinv(P @ At, rcond=1e-10) @ (P @ b)
    return np.concatenate([np.linalg.pinv(Af) @ (b - At @ t), t])


def _jumps(unloaded, n=1000, seed=1):
    k4, k3, keep = _graphs()
    rng = np.random.default_rng(seed)
    q = np.array([[1.0, 0.0, 0.0, 0.0]])
    R = rigid.quat_to_matrix(q)
    out = {"min-norm": [], "couples-last": []}
    for _ in range(n):
        f = rng.normal(size=(6, 3))
        if unloaded:
            f[FAILED] = 0.0
        Fc, Tc = k4.recombine(q, f[None], np.zeros((1, 6, 3)))
        b = k4._rhs(R, Fc, Tc)[0]
        u4 = (k4.S @ b).reshape(6, 3)
        np.testing.assert_allclose(u4, f, atol=1e-12)  # the intact tetrahedron is determinate
        fn4 = np.einsum("ci,ci->c", u4[keep], k4.nhat[keep])
        # the splitter's own operator is the couples-last closure; the minimum-norm split for comparison
        np.testing.assert_allclose(k3.S @ b, couples_last(k3, b), atol=1e-11)
        for name, u in (("min-norm", np.linalg.pinv(k3.A) @ b), ("couples-last", k3.S @ b)):
            np.testing.assert_allclose(k3.A @ u, b, atol=1e-12)  # both balance the loads
            fn = np.einsum("ci,ci->c", u[:15].reshape(5, 3), k3.nhat)
            out[name].append(np.abs(fn - fn4).max() / np.abs(fn4).max())
    return {k: np.percentile(v, [50, 95]) for k, v in out.items()}


def test_the_closure_of_k4_minus_one_bond_is_rank_deficient_by_three():
    _, k3, _ = _graphs()
    assert (k3.A.shape, k3.rank, list(k3.ncouple)) == ((24, 21), 18, [2, 1, 1, 1, 1])


def test_an_unloaded_bond_fails_without_a_jump_only_with_couples_last():
    j = _jumps(unloaded=True)
    print(f"\n[K4 - 1, unloaded failure] jump of the remaining |F_n| / max: min-norm median {j['min-norm'][0]:.3f}"
          f" p95 {j['min-norm'][1]:.3f}; couples-last median {j['couples-last'][0]:.2g}")
    assert j["couples-last"][1] < 1e-12
    assert j["min-norm"][0] == pytest.approx(0.26, abs=0.03)


def test_a_loaded_bond_fails_with_its_load_redistributed_in_both():
    j = _jumps(unloaded=False)
    print(f"\n[K4 - 1, loaded failure] jump / max: min-norm median {j['min-norm'][0]:.3f}, couples-last "
          f"median {j['couples-last'][0]:.3f}")
    assert j["couples-last"][0] == pytest.approx(j["min-norm"][0], rel=0.2)
