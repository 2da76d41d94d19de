"""Two resolved spheres approaching under constant opposite forces (docs/validation.md, "Two
resolved spheres approaching under a constant force"): the runner behind
tests/particles/test_lubrication_approach.py and scripts/calibrate_lubrication.py.

Two free spheres of radius ``a`` (solid/fluid density 2.5) on the x axis of a fully periodic box,
pushed together by F = 6 pi mu a 1e-3 each, with the study's IBM settings (production viscosity
``calibration.nu_production(a)``, calibrated input radius, roma3 kernel, n_iter 3, warm start)
and no soft-sphere spring. The measured resistance is lambda = F/(6 pi mu a U), U = half the
closing rate (physics sheet section 4d), compared with the exact law :func:`lambda_exact`.

Box: 12a x 9a x 9a by default (periodic images 12a apart along the line of centres, 9a across).
Its own effect on lambda, measured at a = 3 against a 16a x 12a x 12a box (prefactor "none", same
start): at most 2.4% over 0.01 <= s/a <= 0.5 (2.1% at s/a = 0.5, 1.9% at 0.1; docs/validation.md).
"""
import resource
import time

import numpy as np

from ..ibm import calibration, ibm, radius_table
from ..ibm.settings import ForcingSettings
from ..lbm import collision, fluid, geometry
from ..particles import interactions, rigid
from ..particles.params import PREFACTOR_CHOICES as LAW_CHOICES
from ..particles.squeeze import lambda_exact  # noqa: F401  (re-exported)
from ..run import suspension

#: lubrication variants of the approach: "none" = the resolved interaction alone
PREFACTOR_CHOICES = ("none", *LAW_CHOICES)
#: the force on each sphere over 6 pi mu a (a velocity, lattice units)
U_FORCE = 1.0e-3
DENSITY_RATIO = 2.5


def approach_run(a, prefactor, box_over_a=(12, 9, 9), gap0_over_a=0.6, precision="float64", n_iter=3,
                 s_stop_over_a=0.008, max_steps=60000):
    """Run the approach from the gap ``gap0_over_a`` a until the gap falls below ``s_stop_over_a``
    a (or ``max_steps``). The spheres start at rest, centred off the lattice nodes (offsets 0.13,
    0.27 across). Returns a dict: ``s_over_a`` (gap/a after each step), ``lam`` (lambda from the
    closing rate, central differences), ``steps``, ``wall_s``, ``nodes`` (fluid nodes),
    ``peak_rss_mb`` (peak resident memory of the process), ``a``, ``nu``, ``prefactor``."""
    if prefactor not in PREFACTOR_CHOICES:
        raise ValueError(f"prefactor = {prefactor!r} is outside the allowed set {PREFACTOR_CHOICES}")
    t0 = time.perf_counter()
    a = float(a)
    nu = calibration.nu_production(a)
    Lx, Ly, Lz = (int(round(b * a)) for b in box_over_a)
    geo = geometry.Geometry(Lx, Ly, Lz, (True, True, True))
    fl = fluid.Fluid(geo, collision.rates(nu), (0.0, 0.0, 0.0), np.dtype(precision).type)
    gap0 = gap0_over_a * a
    c = (Ly / 2 + 0.13, Lz / 2 + 0.27)
    X = np.array([[Lx / 2 - a - gap0 / 2, *c], [Lx / 2 + a + gap0 / 2, *c]])
    b = rigid.Agglomerates.create("sphere", X, [1.0, 0, 0, 0], a, DENSITY_RATIO, Lx=float(Lx))
    ip = interactions.InteractionParams(a=a, mu=nu, u_tau=0.035, rho_s=DENSITY_RATIO,
                                        lubrication=prefactor != "none",
                                        prefactor="classical" if prefactor == "none" else prefactor,
                                        soft_sphere=False, soft_sphere_wall=False)
    inter = interactions.Interactions(ip, interactions.ContactGeometry(float(Lx), float(Ly), float(Lz),
                                                                       (True,) * 3))
    sp = suspension.Suspension(fl, b, ibm.IBM(fl, radius_table.input_radius(a, nu), ForcingSettings(n_iter=n_iter)), inter)
    F = 6 * np.pi * nu * a * U_FORCE
    sp.F_ext = np.array([[F, 0, 0], [-F, 0, 0]])
    sp.T_ext = np.zeros((2, 3))
    gaps = []
    for _ in range(max_steps):
        sp.step()
        gaps.append(b.r[1, 0] - b.r[0, 0] - 2 * a)
        if not np.isfinite(gaps[-1]) or gaps[-1] < s_stop_over_a * a:
            break
    s = np.array(gaps)
    rate = np.gradient(s) if s.size > 1 else np.full(s.shape, np.nan)
    with np.errstate(divide="ignore"):
        lam = -2.0 * U_FORCE / rate        # F = 6 pi mu a U lambda, U = -rate/2
    return dict(s_over_a=s / a, lam=lam, steps=int(s.size), wall_s=time.perf_counter() - t0,
                nodes=int(Lx * Ly * Lz), peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                a=a, nu=nu, prefactor=prefactor)


def binned(res, grid):
    """lambda of a run at the gaps ``grid`` (s/a): the mean of lambda over the steps within a
    log-bin (edges half-way in log between grid points) of each grid point, NaN where the run has
    no step in the bin (e.g. the start transient excluded by the caller)."""
    grid = np.asarray(grid, dtype=np.float64)
    lg = np.log(grid)
    edges = np.concatenate([[lg[0] - 0.5 * (lg[1] - lg[0])], 0.5 * (lg[1:] + lg[:-1]),
                            [lg[-1] + 0.5 * (lg[-1] - lg[-2])]])
    ls = np.log(np.maximum(res["s_over_a"], 1e-300))
    out = np.full(grid.shape, np.nan)
    for k in range(grid.size):
        m = (ls >= edges[k]) & (ls < edges[k + 1]) & np.isfinite(res["lam"])
        if m.any():
            # resistance averaged as a time per gap travelled: lambda ~ dt/ds, so mean of 1/rate
            out[k] = np.mean(res["lam"][m])
    return out
