"""Two resolved spheres pushed together by constant forces in a periodic box, with the radial
lubrication correction (eq. A3): the approach stays finite and monotone down to the saturation
gap, and the measured resistance lambda = F/(6 pi mu a U) (U: half the closing rate) is checked
against the exact two-sphere squeeze law (physics sheet section 4d); ``none`` is the resolved
interaction alone (no correction). Findings in docs/validation.md. Slow (several minutes).

Bands, from the physics and the validation study rather than from this run:

* lambda grows as the gap closes (0.1a, 0.05a, 0.01a), like the exact law, for every variant.
* At s = 0.1a and 0.05a (0.4 and 0.2 lattice units at a = 4) the immersed boundaries over-resolve
  the squeeze flow: their regularised surfaces (3-node stencils overlapping across the gap) act
  as a narrower gap, so the resolved resistance alone is at least the exact one (1.6-2.1x in the
  validation study), and the correction only adds to it: lambda >= lambda_exact.
* At s = 0.01a (0.04 lattice units, well below one lattice spacing) the resolved part saturates
  (near lambda = 36 = 0.68 lambda_exact at a = 4): without correction lambda >= 0.5 lambda_exact;
  with it, its own leading term (C/3 pi)(a/s - a/s0) (47.5 classical, 95 seed, 0.9 and 1.8
  lambda_exact) comes on top of the saturated part: lambda >= lambda_exact.
* Upper bound 4 lambda_exact at every gap: the over-resolved total of the validation study is at
  most 3x exact with the classical prefactor and up to 18% more with the seed's (3.5x), plus ~10%.
"""
import numpy as np
import pytest

from solver.ibm import calibration
from solver.lbm import collision
from solver.lbm import fluid
from solver.lbm import geometry
from solver.ibm import ibm
from solver.particles import interactions
from solver.particles import rigid
from solver import suspension

LAMBDA_EXACT = {0.1: 7.4133, 0.05: 12.711, 0.01: 53.422}  # two equal spheres, F = 6 pi mu a U lambda
#: lower bound of lambda / lambda_exact at s/a = 0.01 (resolved part saturated; see module docstring)
LOW_AT_001 = {"none": 0.5, "classical": 1.0, "seed": 1.0}
HIGH = 4.0


@pytest.mark.slow
@pytest.mark.parametrize("prefactor", ["none", "classical", "seed"])
def test_two_spheres_approach_under_constant_force(prefactor):
    a = 4.0
    nu = calibration.nu_production(a)
    Lx, Ly = int(12 * a), int(6 * a)
    geo = geometry.Geometry(Lx, Ly, Ly, (True, True, True))
    fl = fluid.Fluid(geo, collision.rates(nu), (0.0, 0.0, 0.0), np.float64)
    gap0 = 0.3 * a
    c = (Ly / 2 + 0.13, Ly / 2 + 0.27)
    X = np.array([[Lx / 2 - a - gap0 / 2, *c], [Lx / 2 + a + gap0 / 2, *c]])
    b = rigid.Agglomerates.create("sphere", X, [1.0, 0, 0, 0], a, 2.5, Lx=float(Lx))
    ip = interactions.InteractionParams(a=a, mu=nu, u_tau=0.035, rho_s=2.5, lubrication=prefactor != "none",
                                        prefactor="classical" if prefactor == "none" else prefactor,
                                        soft_sphere=False, soft_sphere_wall=False)
    inter = interactions.Interactions(ip, interactions.ContactGeometry(float(Lx), float(Ly), float(Ly), (True,) * 3))
    sp = suspension.Suspension(fl, b, ibm.IBM(fl, calibration.input_radius(a, nu)), inter)
    F = 6 * np.pi * nu * a * 1e-3
    sp.F_ext = np.array([[F, 0, 0], [-F, 0, 0]])
    sp.T_ext = np.zeros((2, 3))
    gaps = []
    for _ in range(40000):
        sp.step()
        gaps.append(b.r[1, 0] - b.r[0, 0] - 2 * a)
        if gaps[-1] < 0.5 * ip.delta or len(gaps) > 30000:
            break
    s = np.array(gaps)
    assert np.all(np.isfinite(s)) and np.all(np.diff(s) < 0)  # finite and monotone closing
    assert s[-1] < 0.005 * a
    rate = np.gradient(s)
    lam = {}
    for sa, lam_exact in LAMBDA_EXACT.items():
        k = int(np.argmin(np.abs(s - sa * a)))
        assert abs(s[k] / a - sa) < 0.05 * sa         # the approach passed through this gap
        lam[sa] = -2 * F / (6 * np.pi * nu * a * rate[k])   # F = 6 pi mu a U lambda, U = -rate/2
        lead = a / (2 * s[k])
        print(f"\n[{prefactor}] s/a = {s[k] / a:.3f}: lambda = {lam[sa]:.2f}, / exact {lam[sa] / lam_exact:.3f}, "
              f"/ leading-order a/(2s) {lam[sa] / lead:.3f}")
    assert all(np.isfinite(v) and v > 0 for v in lam.values())
    assert lam[0.1] < lam[0.05] < lam[0.01]               # resistance increases as the gap closes
    for sa, lam_exact in LAMBDA_EXACT.items():
        low = LOW_AT_001[prefactor] if sa == 0.01 else 1.0
        assert low <= lam[sa] / lam_exact <= HIGH, (sa, lam[sa] / lam_exact)
