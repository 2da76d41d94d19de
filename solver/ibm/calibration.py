"""Hydrodynamic-radius calibration of the immersed-boundary spheres (Ladd 1994) and the shipped
table that maps a wanted hydrodynamic radius to the IBM input radius.

One Ladd run (``ladd_run``)
---------------------------
A sphere of input radius ``a_input`` is held fixed in a fully periodic cube of side L, i.e. a
simple cubic array of solid fraction phi. A uniform body force g along x acts on every node, the
shell interior included, and drives a creeping flow (particle Reynolds number 2 a U / nu about
1e-3). At steady state the force on the sphere balances the whole driving force, F = rho g L^3
(mean pressure gradient times cell volume, the definition of Zick & Homsy); the IBM's own marker
load -sum F_IBM dV is recorded beside it as a check. The superficial velocity U is the mean of
u_x over *all* nodes, inside the shell too. The hydrodynamic radius a_h solves

    F / (6 pi mu a_h U) = K(phi(a_h)),   phi = 4 pi a_h^3 / (3 L^3),

with the Sangani & Acrivos (1982) series for a simple cubic array,
K = 1 / (1 - 1.7601 chi + chi^3 - 1.5593 chi^6 + 3.9799 chi^8 - 3.0734 chi^10), chi = phi^(1/3)
(within 0.1% of Zick & Homsy's table up to phi = 0.125). a K(phi(a)) grows with a, so the root is
unique; it is found by bisection.

The run starts from the uniform flow that a sphere of radius ``a_guess`` would allow (this skips
most of the slow spin-up of the mean flow, time scale L^3 / (6 pi mu a K)) and stops at steady
state: U is sampled every ``check`` steps, and the run ends when the geometric (Aitken) estimate
of the change still to come and the imbalance |F_IBM - g L^3| / (g L^3) are both below ``tol``.
With the IBM's warm start the steady state is the converged no-slip surface and does not depend
on the number of forcing passes per step, so runs use ``CALIBRATION_N_ITER`` passes, which only
makes the forcing converge in fewer steps (checked in the tests).

Calibration and the table
-------------------------
``calibrate`` finds, for a wanted hydrodynamic radius ``a`` at viscosity ``nu``, the input radius by
secant iterations on ``a_input`` until ``|a_h - a| < tol_radius``. The table stores, per
calibrated (a, nu), the input radius, the offset ``a_h - a_input`` and the run details, together
with the IBM settings (kernel, retraction, warm start; and n_iter where it matters, i.e. without
warm start) and the box rule.

Which viscosities: the production viscosity grows with the resolution. At the seed's Mach number
the steps per 1/gamma_w scale with H = 20 a, so ``nu = (20 a)^2 / (Re_w^2 T)`` with
``T = 1320 a / 6`` gives ``nu = 1.61377 a / 6`` (``nu_production``: 0.807 at a = 3, 1.614 at
a = 6, 3.228 at a = 12). The default grid calibrates every radius at nu = 0.807, 1.614 and 3.228
(``NU_GRID``) plus its own production nu when that lies inside, so (a, nu) can be interpolated.

The lookup of the shipped table (``input_radius``) lives in ``radius_table.py``, which case
validation imports without the fluid or the IBM. Regenerate the table with
``python scripts/calibrate_radius.py --radii 3 4 6 8 12 --out solver/ibm/data/hydrodynamic_radius.json``.
"""
from dataclasses import dataclass, asdict
import math

import numpy as np

from ..lbm import collision
from ..lbm import fluid
from ..lbm import geometry
from . import ibm
# the table this module makes, and its lookup (re-exported for the calibration script and tests)
from .radius_table import TABLE_PATH, CalibrationError, default_settings, input_radius, load_table, settings_match  # noqa: F401
from .settings import ForcingSettings

SA_COEFFS = (1.7601, 1.0, 1.5593, 3.9799, 3.0734)
#: the seed's viscosity at a = 6: H = 120, Re_w = 2.6, 1320 steps per 1/gamma_w
NU_SEED = 120.0 ** 2 / (2.6 ** 2 * 1320.0)
#: viscosities calibrated at every radius by default
NU_GRID = (0.5 * NU_SEED, NU_SEED, 2.0 * NU_SEED)
#: box side L = round(BOX_FACTOR a) (phi = 0.065)
BOX_FACTOR = 4.0
#: forcing passes per step in calibration runs (warm start: the steady state does not depend on it)
CALIBRATION_N_ITER = 30
#: the forcing of a calibration run: the IBM's defaults with CALIBRATION_N_ITER passes
CALIBRATION_FORCING = ForcingSettings(n_iter=CALIBRATION_N_ITER)
#: particle Reynolds number 2 a U / nu of a calibration run (the body force's default)
RE_TARGET = 1e-3
PHI_MAX_SERIES = 0.2


# ---------------------------------------------------------------------------------------------
# simple cubic array drag
# ---------------------------------------------------------------------------------------------
def drag_coefficient_sc(phi):
    """K(phi) = F / (6 pi mu a U) of a simple cubic array (Sangani & Acrivos 1982 series)."""
    chi = np.cbrt(np.asarray(phi, dtype=np.float64))
    c1, c3, c6, c8, c10 = SA_COEFFS
    return 1.0 / (1.0 - c1 * chi + c3 * chi ** 3 - c6 * chi ** 6 + c8 * chi ** 8 - c10 * chi ** 10)


def solid_fraction(a, L):
    """phi = 4 pi a^3 / (3 L^3)."""
    return 4.0 * np.pi * a ** 3 / (3.0 * L ** 3)


def hydrodynamic_radius(F, U, mu, L):
    """The a_h with F / (6 pi mu a_h U) = K(phi(a_h)) in a periodic cube of side L (bisection)."""
    target = F / (6.0 * np.pi * mu * U)
    a_max = L * (3.0 * PHI_MAX_SERIES / (4.0 * np.pi)) ** (1.0 / 3.0)
    def f(a):
        return a * drag_coefficient_sc(solid_fraction(a, L)) - target

    if not (target > 0.0 and math.isfinite(target)):
        raise CalibrationError(f"drag F/(6 pi mu U) = {target!r} must be positive and finite")
    if f(a_max) < 0.0:
        raise CalibrationError(f"drag F/(6 pi mu U) = {target:.4g} needs phi > {PHI_MAX_SERIES}, beyond the series")
    lo, hi = 0.0, a_max
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) < 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13 * L:
            break
    return 0.5 * (lo + hi)


def nu_production(a, Re_w=2.6, T_seed=1320.0, a_seed=6.0, a_over_H=0.05):
    """Production viscosity at radius a with the seed's Mach number: H = a / a_over_H and
    T = T_seed a / a_seed steps per 1/gamma_w."""
    H = a / a_over_H
    return H ** 2 / (Re_w ** 2 * T_seed * a / a_seed)


# ---------------------------------------------------------------------------------------------
# one Ladd run
# ---------------------------------------------------------------------------------------------
@dataclass
class LaddResult:
    a_input: float
    L: int
    nu: float
    g: float
    centre: tuple
    steps: int
    converged: bool
    U: float  # superficial velocity, mean over all nodes
    F: float  # rho g L^3
    F_ibm: float  # -sum F_IBM dV (x)
    K: float  # F / (6 pi mu a_h U)
    a_h: float
    a_h_ibm: float  # a_h from F_ibm instead of rho g L^3
    max_slip_over_U: float
    Re: float

    def as_dict(self):
        return asdict(self)


def default_centre(L):
    """A generic sphere position (on no lattice symmetry point)."""
    return (0.5 * L + 0.13, 0.5 * L + 0.29, 0.5 * L + 0.41)


def ladd_run(a_input, L, nu, *, forcing=CALIBRATION_FORCING, g=None, centre=None, tol=1e-5, max_steps=200000,
             dtype=np.float64, a_guess="auto"):
    """Fixed sphere in a periodic cube of side ``L`` with the body force ``g`` (x) on all nodes;
    runs to steady state and returns a ``LaddResult``. ``forcing``: the IBM's
    ``ForcingSettings``.

    ``g`` defaults to the value that gives 2 a U / nu ~ ``RE_TARGET``; ``a_guess`` ('auto':
    a_input + 0.2; None: start from rest) sets the initial uniform flow. Convergence is checked
    every ~1/8 of the slowest viscous decay time to ``tol`` (relative), within ``max_steps``.
    """
    L = int(L)
    if a_guess == "auto":
        a_guess = a_input + 0.2
    K0 = drag_coefficient_sc(solid_fraction(a_input, L))
    if g is None:
        U0 = 0.5 * RE_TARGET * nu / a_input
        g = float(U0 * 6.0 * np.pi * nu * a_input * K0 / L ** 3)
    geo = geometry.Geometry(L, L, L, periodic=(True, True, True))
    fl = fluid.Fluid(geo, collision.rates(nu), body_force=(g, 0.0, 0.0), dtype=dtype)
    if a_guess is not None:
        U0 = g * L ** 3 / (6.0 * np.pi * nu * a_guess * drag_coefficient_sc(solid_fraction(a_guess, L)))
        n_f = fl.fluid_nodes.size
        u0 = np.zeros((3, n_f))
        u0[0] = U0
        fl.initialise(np.ones(n_f), u0)
    ib = ibm.IBM(fl, a_input, forcing, inner="none", measure_slip=True)
    c = np.array([default_centre(L) if centre is None else centre], dtype=np.float64)
    zero = np.zeros((1, 3))
    nodes = fl.fluid_nodes
    check = max(10, int(round(0.05 * L * L / nu)))  # ~ 1/8 of the slowest viscous decay time
    Fbody = g * L ** 3
    Us = []
    converged = False
    U = Fi = slip = 0.0
    n = 0
    while n < max_steps:
        fl.prepare()
        ib.forces(c, zero, zero)
        if (n + 1) % check == 0:
            rho, j = fl.moments_at(nodes)
            Fx = ib.force.reshape(3, -1)[0, nodes] + g
            U = float(np.mean((j[0] + 0.5 * Fx) / rho))
            Fi = float(ib.F_ibm[0, 0])
            slip = float(ib.slip.max())
            Us.append(U)
            if len(Us) >= 3:
                d1, d2 = Us[-2] - Us[-3], Us[-1] - Us[-2]
                rest = max(abs(d1), abs(d2))
                if d1 != 0.0 and 0.0 <= d2 / d1 < 0.95:
                    r = d2 / d1
                    rest = abs(d2) * max(1.0, r / (1.0 - r))
                converged = rest < tol * abs(U) and abs(Fi - Fbody) < tol * Fbody
        fl.step(ib.force)
        ib.clear()
        n += 1
        if converged:
            break
    mu = nu
    a_h = hydrodynamic_radius(Fbody, U, mu, L)
    return LaddResult(
        a_input=float(a_input), L=L, nu=float(nu), g=g, centre=tuple(float(x) for x in c[0]), steps=n,
        converged=converged, U=U, F=Fbody, F_ibm=Fi, K=Fbody / (6 * np.pi * mu * a_h * U), a_h=a_h,
        a_h_ibm=hydrodynamic_radius(Fi, U, mu, L), max_slip_over_U=slip / U, Re=2 * a_h * U / nu)


def calibrate(a, nu, *, L=None, offset_guess=0.25, tol_radius=1e-3, max_iter=6, log=None, **kw):
    """Input radius that gives hydrodynamic radius ``a`` at viscosity ``nu`` (``kw`` go to
    :func:`ladd_run`). Returns ``(a_input, runs)`` with the ``LaddResult`` of every run.

    Secant iterations on ``a_input``. a_h(a_input) has small steps where the marker count
    changes by one (about 0.002 lattice units at a = 4), so a target lying on a step may not be
    hit within ``tol_radius``; then the run closest to the target is taken if it is within
    ``3 tol_radius``."""
    L = int(round(BOX_FACTOR * a)) if L is None else int(L)
    runs = []

    def run(x):
        r = ladd_run(x, L, nu, **kw)
        runs.append(r)
        if log:
            log(r)
        return r

    x0 = a - offset_guess
    r0 = run(x0)
    slope = 1.0
    x1 = x0 + (a - r0.a_h)
    for _ in range(max_iter):
        if abs(runs[-1].a_h - a) < tol_radius:
            break
        r1 = run(x1)
        if abs(r1.a_h - a) < tol_radius:
            break
        if x1 != x0:
            s = (r1.a_h - r0.a_h) / (x1 - x0)
            if 0.5 < s < 2.0 and abs(x1 - x0) > 5e-3:  # ignore slopes across marker-count steps
                slope = s
        x0, r0, x1 = x1, r1, x1 + (a - r1.a_h) / slope
    best = min(runs, key=lambda r: abs(r.a_h - a))
    if abs(best.a_h - a) > 3.0 * tol_radius:
        raise CalibrationError(f"calibration of a = {a} at nu = {nu}: closest a_h = {best.a_h:.5f}")
    return best.a_input, runs


def default_nus(a):
    """The viscosities calibrated at radius a by default: ``NU_GRID`` plus the production nu
    when it lies inside the grid's range."""
    nl = set(NU_GRID)
    nup = nu_production(a)
    if NU_GRID[0] * (1 - 1e-9) <= nup <= NU_GRID[-1] * (1 + 1e-9) and min(abs(nup - x) for x in NU_GRID) > 1e-6:
        nl.add(nup)
    return sorted(nl)


def build_table(radii, nus=None, *, settings=None, box_factor=BOX_FACTOR, tol=1e-5, tol_radius=1e-3,
                n_iter_runs=CALIBRATION_N_ITER, log=None):
    """Calibrate every (a, nu) and return the table dict. ``nus``: None = :func:`default_nus` of
    each radius, or one list for all radii. ``n_iter_runs``: forcing passes in the runs (used only
    with warm start; without it the runs use the settings' n_iter)."""
    settings = dict(ForcingSettings().as_dict(), **(settings or {}))
    n_iter = n_iter_runs if settings["warm_start"] else settings["n_iter"]
    run_kw = dict(forcing=ForcingSettings(**dict(settings, n_iter=n_iter)), tol=tol)
    entries = []
    for a in radii:
        L = int(round(box_factor * a))
        guess = 0.25
        for nu in (default_nus(a) if nus is None else list(nus)):
            a_in, runs = calibrate(a, nu, L=L, offset_guess=guess, tol_radius=tol_radius, log=log, **run_kw)
            last = min(runs, key=lambda r: abs(r.a_input - a_in))
            guess = last.a_h - a_in
            entries.append(dict(a=float(a), nu=float(nu), a_input=float(a_in), a_h=last.a_h,
                                offset=last.a_h - a_in, L=L, phi=solid_fraction(last.a_h, L),
                                K=last.K, K_ibm=last.F_ibm / (6 * np.pi * nu * last.a_h * last.U),
                                Re=last.Re, steps=last.steps, converged=last.converged,
                                runs=len(runs)))
    stored = dict(settings)
    if settings["warm_start"]:
        stored["n_iter"] = None  # not part of the calibration (see settings_match)
    return dict(
        description="Ladd calibration of the IBM spheres: input radius a_input that gives the "
                    "hydrodynamic radius a (= a_h) at viscosity nu; one sphere held fixed in a "
                    "periodic cube of side L, body force on all nodes, K from the Sangani-Acrivos "
                    "series. offset = a_h - a_input.",
        settings=stored,
        method=dict(collision="trt", magic=collision.MAGIC_DEFAULT, box=f"L = round({box_factor:g} a)",
                    marker_count="round(pi/3 (12 r^2 + 1)), r = a_input - retraction",
                    marker_volume="(4 pi/3)((r + 1/2)^3 - (r - 1/2)^3) / N_L",
                    n_iter_runs=n_iter, centre="L/2 + (0.13, 0.29, 0.41)", tol=tol,
                    tol_radius=tol_radius, dtype="float64", Re_target=RE_TARGET),
        entries=entries,
    )
