"""Speed against error of the study's cost knobs at a = 3: multi-direct passes (``ibm.n_iter``)
and time steps per 1/gamma_w, on (1) the free doublet in simple
shear (half-turn period and peak |F_n*| against the creeping-flow values of the physics sheet)
and (2) a short multiphase channel case (quadruplets, phi = 0.062, uniform channel: mean,
standard deviation and 1st/99th percentiles of F_n* against the reference settings, with a second
seed of the reference for the sampling noise of so short a window).

    python scripts/profile_knobs.py --out docs/data/profile_knobs.json [--jobs 2] [--stats 6]

Each run goes through ``solver.case.validate`` and ``solver.run.CaseRun`` on one thread; ``--jobs``
runs go at a time. Prints a Markdown table; ``--out`` keeps the numbers.
"""
import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

HALF_PERIOD, FN_REF = 7.80, 19.2  # physics sheet 4c (creeping flow)

#: (label, steps per 1/gamma_w, n_iter)
SETTINGS = [("reference", 660, 3), ("n_iter 2", 660, 2), ("n_iter 1", 660, 1), ("500 steps", 500, 3),
            ("500 steps + n_iter 1", 500, 1)]
#: the channel runs (each takes minutes): these labels of SETTINGS
CHANNEL = ("reference", "n_iter 1", "500 steps + n_iter 1")


def _run(spec):
    import numba
    import numpy as np
    import xarray as xr

    from solver import case as case_mod
    from solver import run as run_mod

    numba.set_num_threads(1)
    kind, label, T, n_iter, seed, stats = spec
    if kind == "doublet_shear":
        T = 650 if T == 660 else T  # the couette scene's viscosity at 660 falls just below the calibrated range
        raw = {"scene": "couette", "agglomerate": "doublet", "resolution": {"a": 3, "steps_per_shear_time": T},
               "box_over_a": [12, 12, 12], "initial_axis": [1.0, 0.0, 0.0], "time": {"spinup": 0.0, "stats": 8.8},
               "sampling": {"every": 0.05}, "precision": "float64",
               "ibm": {"n_iter": n_iter}}
    else:
        raw = {"scene": "channel", "agglomerate": "quadruplet", "phi": 0.062, "h_over_H": 0.0,
               "resolution": {"a": 3, "steps_per_shear_time": T}, "initial_flow": "developed",
               "time": {"spinup": 2.0, "stats": stats}, "sampling": {"every": 0.5}, "precision": "float32",
               "mach_cap": 0.2, "seed": seed, "ibm": {"n_iter": n_iter}}
    case = case_mod.validate(raw)
    out = os.path.join(tempfile.mkdtemp(prefix="knobs_"), "run.nc")
    t0 = time.perf_counter()
    run_mod.CaseRun(case, out).run()
    wall = time.perf_counter() - t0
    ds = xr.open_dataset(out)
    res = dict(problem=kind, label=label, steps_per_shear_time=T, n_iter=n_iter, seed=seed,
               wall_s=wall)
    if kind == "doublet_shear":
        sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "scenes"))
        from test_shear_validation import doublet_analysis

        B, C, t_half, peak = doublet_analysis(ds)
        res.update(half_period=t_half, peak=peak, period_error=t_half / HALF_PERIOD - 1, peak_error=peak / FN_REF - 1)
    else:
        sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "workflow", "scripts"))
        import tables

        row = tables.case_row(out)
        res.update(mean=row["Fn_mean"], std=row["Fn_std"], p01=row["Fn_p01"], p99=row["Fn_p99"],
                   samples=row["samples"], peak_mach=float(ds["mach_max"].max()))
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--stats", type=float, default=6.0, help="statistics window of the channel runs (1/gamma_w)")
    ap.add_argument("--only", choices=["doublet_shear", "channel"], default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    specs = []
    for kind in ("doublet_shear", "channel"):
        if args.only and kind != args.only:
            continue
        for label, T, n_iter in SETTINGS:
            if kind == "doublet_shear" or label in CHANNEL:
                specs.append((kind, label, T, n_iter, 1, args.stats))
        if kind == "channel":
            specs.append((kind, "reference, seed 2", 660, 3, 2, args.stats))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as ex:
        results = list(ex.map(_run, specs))
    total = time.perf_counter() - t0
    for r in results:
        print(json.dumps(r))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(results=results, wall_s=total, command=" ".join(sys.argv)), f, indent=1)
    print(f"total wall time {total:.0f} s")


if __name__ == "__main__":
    main()
