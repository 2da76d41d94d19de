"""One run of a reference problem of the speed-against-error study, timed: ``run_problem(problem,
knobs)`` returns the records (one per measured quantity) of the table
``results/speed_vs_error/table.csv``: problem, the knobs, quantity, measured, reference, error
(relative), wall seconds, lattice updates per second (MLUPS: fluid nodes x steps / wall time) and
the peak resident memory of the process.

Problems and their knobs (defaults in ``PROBLEMS``):

* ``duct``: square duct of side H = 20 a at the production viscosity; error: relative L2 of u_x
  against the series (``duct.py``). Knobs a, precision.
* ``ridge``: steady channel with the ridge, h/H; quantity: flow rate over the empty duct's
  (``ridge.py``); its error is taken against the finest run by the workflow (reference NaN
  here). Knobs a, precision, h_over_H, steps_per_shear_time (default: the production value).
* ``sc_drag``: held calibrated sphere in a periodic cube of 4a; error against the simple-cubic
  array (``drag.py``). Knobs a, precision, n_iter.
* ``doublet_shear``: free touching doublet in simple shear; half-turn period and peak |F_n*|
  against the creeping-flow values (``shear.py``). Knobs a, steps_per_shear_time (at the run's a,
  scaled from a = 3), precision, n_iter, inner (the inner fluid: lattice | rigid, ``ibm.inner``).
* ``approach``: two spheres pushed together; lambda(s) against the exact two-sphere law at
  s/a = 0.01 ... 0.5, worst relative error (``approach.py``). Knobs a, prefactor, precision,
  n_iter.
* ``multiphase``: quadruplets at phi = 0.062 in the uniform channel, a short window; mean, std,
  1st/99th percentiles of F_n* (reference: the workflow takes the base run; ``channel.py``). Knobs a,
  steps_per_shear_time, precision, n_iter, prefactor, seed, inner.

Knob ``steps_per_shear_time`` is always given at a = 3 and scaled with a (the production value is
660 at a = 3, the seed's 1320 at a = 6: the same Mach number at every a).
"""
import math
import resource
import time

import numpy as np

from ..ibm.calibration import nu_production
from .approach import approach_run, lambda_exact
from .channel import channel_stats
from .drag import sc_drag
from .duct import duct_flow
from .ridge import flow_rate
from .shear import FN_REF, HALF_PERIOD, doublet_analysis, shear_run

#: problem -> default knobs
PROBLEMS = {
    "duct": dict(a=3.0, precision="float64"),
    "ridge": dict(a=3.0, precision="float64", h_over_H=0.2, steps_per_shear_time=None),
    "sc_drag": dict(a=3.0, precision="float64", n_iter=3),
    "doublet_shear": dict(a=3.0, steps_per_shear_time=650, precision="float64", n_iter=3, inner="lattice"),
    "approach": dict(a=3.0, prefactor="classical", precision="float64", n_iter=3),
    "multiphase": dict(a=3.0, steps_per_shear_time=660, precision="float32", n_iter=3, prefactor="classical",
                       seed=1, spinup=2.0, stats=6.0, inner="lattice"),
}
PRECISIONS = ("float32", "float64")
INNER = ("lattice", "rigid")


class ProblemError(ValueError):
    """An unknown problem or knob, or a knob value outside its range."""


def knobs_for(problem, given):
    """The problem's default knobs updated with ``given`` (checked: names and types)."""
    if problem not in PROBLEMS:
        raise ProblemError(f"problem = {problem!r} is outside the allowed set: {' | '.join(PROBLEMS)}")
    knobs = dict(PROBLEMS[problem])
    for k, v in given.items():
        if k not in knobs:
            raise ProblemError(f"{problem}: knob {k!r} is outside the allowed set: {' | '.join(knobs)}")
        knobs[k] = v
    if knobs["precision"] not in PRECISIONS:
        raise ProblemError(f"{problem}: precision = {knobs['precision']!r} is outside the allowed set: float32 | float64")
    if not (float(knobs["a"]) >= 1.0):
        raise ProblemError(f"{problem}: a = {knobs['a']!r} is outside the allowed range: >= 1 lattice unit")
    if "inner" in knobs and knobs["inner"] not in INNER:
        raise ProblemError(f"{problem}: inner = {knobs['inner']!r} is outside the allowed set: {' | '.join(INNER)}")
    if "n_iter" in knobs and not (int(knobs["n_iter"]) >= 1):
        raise ProblemError(f"{problem}: n_iter = {knobs['n_iter']!r} is outside the allowed range: integer >= 1")
    return knobs


def _dtype(p):
    return np.float32 if p == "float32" else np.float64


def _production_steps(a):
    """Steps per 1/gamma_w at the production viscosity of radius a (660 at a = 3, the seed's 1320 at 6)."""
    return 660.0 * a / 3.0


def _rows(problem, knobs, items, wall, nodes, steps):
    """Records of one run: ``items`` (quantity, measured, reference[, error]); without an error
    given, error = measured / reference - 1 (NaN without a reference)."""
    mlups = nodes * steps / wall / 1e6 if wall > 0 and steps else float("nan")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out = []
    for item in items:
        quantity, measured, reference = item[:3]
        if len(item) > 3:
            err = item[3]
        else:
            err = (measured / reference - 1.0) if reference and math.isfinite(reference) else float("nan")
        out.append(dict(problem=problem, **{f"knob_{k}": v for k, v in knobs.items()}, quantity=quantity,
                        measured=float(measured), reference=float(reference), error=float(err), wall_s=float(wall),
                        mlups=float(mlups), peak_rss_mb=float(rss)))
    return out


def run_problem(problem, given=None):
    """Run one problem with the knobs ``given`` (the rest default); returns its records."""
    knobs = knobs_for(problem, given or {})
    a, dtype = float(knobs["a"]), _dtype(knobs["precision"])
    t0 = time.perf_counter()
    if problem == "duct":
        H = int(round(a / 0.05))
        err, ux, _, _, steps = duct_flow(H, nu_production(a), dtype=dtype, tol=1e-9 if dtype == np.float64 else 1e-7)
        return _rows(problem, knobs, [("u_x, relative L2 error", err, 0.0, err)], time.perf_counter() - t0,
                     2 * H * H, steps)
    if problem == "ridge":
        T = float(knobs["steps_per_shear_time"]) * a / 3.0 if knobs["steps_per_shear_time"] else _production_steps(a)
        q, steps, nodes = flow_rate(a, float(knobs["h_over_H"]), T, dtype=dtype)
        return _rows(problem, knobs, [("flow rate / empty duct", q, float("nan"))], time.perf_counter() - t0, nodes, steps)
    if problem == "sc_drag":
        err, r = sc_drag(a, n_iter=int(knobs["n_iter"]), dtype=dtype)
        return _rows(problem, knobs, [("drag K / K_SC", 1.0 + err, 1.0, err)], time.perf_counter() - t0, r.L ** 3,
                     r.steps)
    if problem == "doublet_shear":
        T = float(knobs["steps_per_shear_time"]) * a / 3.0
        ds, _ = shear_run("doublet", a, T, 8.8, precision=knobs["precision"], n_iter=int(knobs["n_iter"]),
                          inner=knobs["inner"])
        _, _, t_half, peak = doublet_analysis(ds)
        nodes, steps = int(ds.attrs["fluid_nodes"]), int(round(8.8 * T))
        return _rows(problem, knobs, [("half-turn period", t_half, HALF_PERIOD), ("peak |F_n*|", peak, FN_REF)],
                     time.perf_counter() - t0, nodes, steps)
    if problem == "approach":
        r = approach_run(a, knobs["prefactor"], precision=knobs["precision"], n_iter=int(knobs["n_iter"]))
        s, lam = np.asarray(r["s_over_a"]), np.asarray(r["lam"])
        items = []
        for sa in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5):
            k = int(np.argmin(np.abs(s - sa)))
            ok = abs(s[k] / sa - 1) < 0.05
            items.append((f"lambda at s/a = {sa:g}", float(lam[k]) if ok else float("nan"), float(lambda_exact(sa))))
        return _rows(problem, knobs, items, time.perf_counter() - t0, r["nodes"], r["steps"])
    if problem == "multiphase":
        r = channel_stats({"resolution": {"a": a, "steps_per_shear_time": float(knobs["steps_per_shear_time"]) * a / 3.0},
                           "ibm": {"n_iter": int(knobs["n_iter"]), "inner": knobs["inner"]}, "precision": knobs["precision"],
                           "interactions": {"prefactor": knobs["prefactor"]}, "seed": int(knobs["seed"]),
                           "time": {"spinup": float(knobs["spinup"]), "stats": float(knobs["stats"])}})
        items = [(q, r[q], float("nan")) for q in ("mean", "std", "p01", "p99")] + [("peak Mach", r["peak_mach"], float("nan"))]
        return _rows(problem, knobs, items, time.perf_counter() - t0, r["fluid_nodes"], r["steps"])
    raise ProblemError(problem)
