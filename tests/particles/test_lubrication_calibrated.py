"""The exact two-sphere squeeze law (physics sheet section 4d) and the calibrated lubrication law
(``prefactor: calibrated``): its table, its kernels (explicit force, potential, increments, the
implicit link impulse of both schemes, the limit on its negative part) and its range check."""
import math

import numpy as np
import pytest

from solver.particles import lubrication as lub
from solver.particles import squeeze
from solver.particles.params import InteractionParams
from solver.validation.approach import lambda_exact

#: physics sheet section 4d, two equal spheres, F = 6 pi mu a U lambda (U: half the closing rate)
SHEET = {4: 1.3302, 2: 1.5967, 1: 2.0387, 0.5: 2.7724, 0.2: 4.6255, 0.1: 7.4133, 0.05: 12.711,
         0.01: 53.422, 0.001: 504.45}
A, MU = 3.0, 0.8068854222700376


def test_lambda_exact_against_the_physics_sheet():
    sa = np.array(list(SHEET))
    got = lambda_exact(sa)
    np.testing.assert_allclose(got, list(SHEET.values()), rtol=1e-3)
    assert got.shape == sa.shape and float(lambda_exact(0.1)) == pytest.approx(7.4133, rel=1e-4)
    assert np.all(np.diff(lambda_exact(np.geomspace(1e-3, 10, 30))) < 0)   # decreasing with the gap
    assert lambda_exact(1e-3) == pytest.approx(0.5e3 + 0.45 * math.log(1e3) + 1.35, rel=1e-4)


@pytest.fixture(scope="module")
def law():
    return InteractionParams(a=A, mu=MU, u_tau=0.035, rho_s=2.5, prefactor="calibrated").pair_lub_law(True)


def test_table_interpolates_the_difference_and_tapers_to_zero(law):
    assert law.s0 == pytest.approx(0.5 * A) and law.c == pytest.approx(3 * math.pi * MU * A)
    assert law.neg_rate == pytest.approx(lub.NEGATIVE_RATE_LIMIT * MU / A ** 2)
    for sa in (0.012, 0.03, 0.1, 0.3):
        want = lambda_exact(sa) - squeeze.lambda_ibm(sa, A)
        assert lub._table_slope(sa * A, law, -math.inf) == pytest.approx(want, rel=2e-3, abs=2e-3)
    assert lub._table_slope(0.1 * A, law, -math.inf) < 0          # the IBM over-resolves there
    # saturated below the table's smallest gap: lambda_exact(s) - lambda_IBM(0.01)
    assert lub._table_slope(0.003 * A, law, -math.inf) == pytest.approx(
        lambda_exact(0.003) - squeeze.lambda_ibm(0.01, A), rel=2e-3)
    assert lub._table_slope(law.s0, law, -math.inf) == 0.0
    assert abs(lub._table_slope(law.s0 * (1 - 1e-9), law, -math.inf)) < 1e-6   # continuous at s0
    assert lub.explicit_force(0.1 * A, 0.01, law) == pytest.approx(
        -law.c * lub._table_slope(0.1 * A, law, -math.inf) * 0.01)


@pytest.mark.parametrize("s,ds", [(0.3, 0.15), (0.3, -0.15), (0.06, 1.3), (0.9, 1e-9), (3e-4, 1.4),
                                  (1.5, -1.49), (0.01, -0.0099)])
def test_increment_is_the_integral_of_the_table(law, s, ds):
    lo, hi = min(s, s + ds), max(s, s + ds)
    x = np.unique(np.concatenate([np.linspace(lo, hi, 50001), np.geomspace(lo, hi, 50001)]))
    f = np.array([lub._table_slope(v, law, -math.inf) for v in x])
    want = np.trapezoid(f, x) * np.sign(ds)
    assert lub.table_increment(s, ds, law, -math.inf) == pytest.approx(want, rel=1e-6, abs=1e-12)
    assert lub.law_potential(s + ds, law) - lub.law_potential(s, law) == pytest.approx(want, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("scheme", [0, 1])
def test_implicit_impulse_keeps_the_sign_and_limits_the_negative_part(law, scheme):
    W, dt = 2.0 / (2.5 * 4 / 3 * math.pi * A ** 3), 1.0
    for s in (0.01, 0.1, 0.3, 1.0):       # lu: positive correction at 0.01, negative above
        for b in (-0.01, -1e-4, 1e-4):
            J = lub.link_impulse(b, s, dt, W, law, scheme)
            x = b + W * J
            assert np.isfinite(J) and np.sign(x) == np.sign(b)
            zeta = law.c * lub._table_slope(s, law, -math.inf)
            if zeta < 0:              # anti-damping: |x| grows, by at most 1/(1 - limit)
                assert abs(b) <= abs(x) <= abs(b) / (1 - law.neg_rate * dt) * (1 + 1e-12)
            else:
                assert abs(x) <= abs(b)
            if scheme == 0:           # frozen gap: x = b/(1 + W max(zeta, -limit/W) dt)
                assert x == pytest.approx(b / (1 + max(W * zeta, -law.neg_rate) * dt), rel=1e-12)


def test_eq_a3_laws_have_no_table_and_the_range_is_checked():
    p = InteractionParams(a=A, mu=MU, u_tau=0.035, rho_s=2.5)
    assert p.pair_lub_law(True).dl.shape == (0,) and p.pair_s0 == p.s0
    with pytest.raises(ValueError, match="interactions.prefactor.*3, 6"):
        InteractionParams(a=8.0, mu=MU, u_tau=0.035, rho_s=2.5, prefactor="calibrated")
    with pytest.raises(ValueError, match="allowed set"):
        InteractionParams(a=A, mu=MU, u_tau=0.035, rho_s=2.5, prefactor="exact")
    # between tabulated radii: linear in a
    mid = squeeze.lambda_ibm(0.05, 3.5)
    assert mid == pytest.approx(0.5 * (squeeze.lambda_ibm(0.05, 3.0) + squeeze.lambda_ibm(0.05, 4.0)))
