"""Two resolved spheres pushed together by constant forces in a periodic box, with the radial
lubrication correction (eq. A3): the approach stays finite and monotone down to the saturation
gap, and the closing rate is reported against the leading-order law (A2) and the exact two-sphere
resistance (physics sheet section 4d); ``none`` is the resolved interaction alone (no correction).
Findings in docs/validation.md. Slow (several minutes)."""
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
    for sa, lam in LAMBDA_EXACT.items():
        k = int(np.argmin(np.abs(s - sa * a)))
        lead = -2 * F / (6 * np.pi * nu * a * a / (2 * s[k]))
        exact = -2 * F / (6 * np.pi * nu * a * lam)
        print(f"\n[{prefactor}] s/a = {s[k] / a:.3f}: closing rate / leading-order law = {rate[k] / lead:.3f}, "
              f"/ exact two-sphere law = {rate[k] / exact:.3f}")
