"""Two resolved spheres pushed together by constant forces in a periodic box
(``solver.validation.approach.approach_run``): the approach stays finite and monotone down to
s = 0.008a, and the measured resistance lambda = F/(6 pi mu a U) (U: half the closing rate) is
checked against the exact two-sphere squeeze law (physics sheet section 4d, ``lambda_exact``).
``none`` is the resolved interaction alone. Findings and the full tables in docs/validation.md.

Bands, from the physics and the validation study rather than from one run:

* eq. A3 (``classical``, ``seed``) and ``none`` (slow): at s = 0.1a and 0.05a the immersed
  boundaries over-resolve the squeeze flow (their regularised surfaces overlap across the gap and
  act as a narrower one): the resolved resistance alone is 1.6-2.1x the exact one, and eq. A3 only
  adds to it: lambda >= lambda_exact. At s = 0.01a the resolved part saturates (0.5-1x exact):
  without correction lambda >= 0.5 lambda_exact; with it, its leading term comes on top:
  lambda >= lambda_exact. Upper bound 4 lambda_exact (the over-resolved total of the study is at
  most 3.5x exact).
* ``calibrated``: the correction 3 pi mu a (lambda_exact - lambda_IBM) of the shipped table. Where
  it is positive (s < ~0.025a at a = 3, the saturated resolved part) the total comes within 30%
  of exact (measured 0.97-1.26 at a = 3: the resolved part is not quite additive, it depends on
  the approach history). Where it is negative (the over-resolved range) it must be limited for
  stability (``lubrication.NEGATIVE_RATE_LIMIT``: W |zeta| <= nu/a^2; unlimited, the approach
  runs away into contact at s ~ 0.19a, measured): the total is then below the resolved one but
  still up to 1.6x exact near s = 0.1a (measured 1.60 at a = 3, 1.84 at a = 4; for single spheres
  the limit removes at most (2/9)(rho_s/rho) = 0.56 from lambda at any radius). Bands over
  0.01 <= s/a <= 0.5: lambda >= 0.85 lambda_exact, lambda <= max(1.3 lambda_exact, 1.05
  lambda_IBM) (never worse than the resolved part alone), within 15% of exact for s/a >= 0.25,
  within 30% where the correction is positive, and below the tabulated resolved resistance wherever the
  correction is negative by more than 5%.
"""
import numpy as np
import pytest

from solver.particles import squeeze
from solver.validation.approach import approach_run, binned, lambda_exact

LAMBDA_EXACT = {0.1: 7.4133, 0.05: 12.711, 0.01: 53.422}  # two equal spheres, F = 6 pi mu a U lambda
#: lower bound of lambda / lambda_exact at s/a = 0.01 (resolved part saturated; see module docstring)
LOW_AT_001 = {"none": 0.5, "classical": 1.0, "seed": 1.0}
HIGH = 4.0
GRID = np.geomspace(0.01, 0.5, 20)


def _run(a, prefactor):
    res = approach_run(a, prefactor)
    s = res["s_over_a"]
    assert np.all(np.isfinite(s)) and np.all(np.diff(s) < 0)  # finite and monotone closing
    assert s[-1] < 0.01
    return res


@pytest.mark.slow
@pytest.mark.parametrize("prefactor", ["none", "classical", "seed"])
def test_two_spheres_approach_under_constant_force(prefactor):
    res = _run(4.0, prefactor)
    s, lam_steps = res["s_over_a"], res["lam"]
    lam = {}
    for sa, lam_exact in LAMBDA_EXACT.items():
        k = int(np.argmin(np.abs(s - sa)))
        assert abs(s[k] - sa) < 0.05 * sa         # the approach passed through this gap
        lam[sa] = lam_steps[k]
        print(f"\n[{prefactor}] s/a = {s[k]:.3f}: lambda = {lam[sa]:.2f}, / exact {lam[sa] / lam_exact:.3f}")
    assert all(np.isfinite(v) and v > 0 for v in lam.values())
    assert lam[0.1] < lam[0.05] < lam[0.01]               # resistance increases as the gap closes
    for sa, lam_exact in LAMBDA_EXACT.items():
        low = LOW_AT_001[prefactor] if sa == 0.01 else 1.0
        assert low <= lam[sa] / lam_exact <= HIGH, (sa, lam[sa] / lam_exact)


def _check_calibrated(a, res=None):
    res = _run(a, "calibrated") if res is None else res
    lam = binned(res, GRID)
    exact = lambda_exact(GRID)
    ibm = squeeze.lambda_ibm(GRID, a)
    r = lam / exact
    for k in range(GRID.size):
        print(f"\n[calibrated a = {a:g}] s/a = {GRID[k]:.4f}: lambda = {lam[k]:.3f}, exact {exact[k]:.3f}, "
              f"/ exact {r[k]:.3f}, resolved alone (table) {ibm[k]:.3f}")
    assert np.all(np.isfinite(lam))
    assert np.all(0.85 <= r) and np.all(lam <= np.maximum(1.3 * exact, 1.05 * ibm)), r
    assert np.all(np.abs(r[GRID >= 0.25] - 1) <= 0.15), r
    assert np.all(np.abs(r[exact > ibm] - 1) <= 0.30), r
    negative = exact < 0.95 * ibm
    assert np.all(lam[negative] < ibm[negative]), (lam, ibm)


def test_calibrated_approach_a3():
    _check_calibrated(3.0)


@pytest.mark.slow
@pytest.mark.parametrize("a", [4.0, 6.0])
def test_calibrated_approach_slow(a):
    _check_calibrated(a)
