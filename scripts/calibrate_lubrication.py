"""Tabulate the resolved squeeze resistance lambda_IBM(s/a) of two approaching spheres (no
lubrication correction) for the calibrated lubrication law (``interactions.prefactor:
calibrated``; solver/particles/squeeze.py) and write solver/particles/data/lubrication_calibration.csv.

Per radius: ``solver.validation.approach.approach_run(a, "none")`` (12a x 9a x 9a periodic box,
production viscosity, calibrated input radius, roma3, n_iter 3, warm start, float64), per-step
lambda from the closing rate averaged in log-bins around a log-spaced s/a grid.

    PYTHONPATH=$PWD python scripts/calibrate_lubrication.py --radii 3 4 6 [--runs DIR]

``--runs DIR`` keeps each run's per-step arrays (``approach_a{a}[_{prefactor}].npz``) and reuses
them. ``--compare`` runs the other prefactors too (classical, seed, calibrated; the calibrated one
uses the shipped table) and prints the markdown table of docs/validation.md instead of writing the CSV:

    PYTHONPATH=$PWD python scripts/calibrate_lubrication.py --radii 3 4 6 --runs DIR --compare
"""
import argparse
import datetime
from pathlib import Path

import numpy as np

from solver.particles.squeeze import TABLE_PATH
from solver.validation.approach import approach_run, binned, lambda_exact

GRID = np.geomspace(0.01, 0.5, 20)
BOX = (12, 9, 9)
GAP0 = 0.6


def run(a, runs, prefactor="none"):
    tag = "" if prefactor == "none" else f"_{prefactor}"
    f = runs / f"approach_a{a:g}{tag}.npz" if runs else None
    if f is not None and f.exists():
        return dict(np.load(f))
    res = approach_run(a, prefactor, box_over_a=BOX, gap0_over_a=GAP0)
    if f is not None:
        f.parent.mkdir(parents=True, exist_ok=True)
        np.savez(f, **res)
    print(f"a = {a:g}, {prefactor}: {res['steps']} steps, {res['wall_s']:.0f} s, {res['nodes']} nodes, "
          f"peak RSS {res['peak_rss_mb']:.0f} MB", flush=True)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--radii", type=float, nargs="+", default=[3.0, 4.0, 6.0])
    ap.add_argument("--runs", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=TABLE_PATH)
    ap.add_argument("--compare", action="store_true")
    args = ap.parse_args(argv)
    exact = lambda_exact(GRID)
    if args.compare:
        return compare(args.radii, args.runs, exact)
    lines = []
    for a in args.radii:
        lam = binned(run(a, args.runs), GRID)
        if not np.all(np.isfinite(lam)):
            raise SystemExit(f"a = {a:g}: the approach did not cover the grid {GRID[0]:g} .. {GRID[-1]:g}")
        lines += [f"{a:g},{sa:.6g},{li:.6g},{le:.6g}" for sa, li, le in zip(GRID, lam, exact)]
    head = [f"# lambda_IBM of two approaching resolved spheres (no lubrication correction), {datetime.date.today()}",
            "# PYTHONPATH=$PWD python scripts/calibrate_lubrication.py --radii "
            + " ".join(f"{a:g}" for a in args.radii),
            f"# approach_run(a, 'none'): periodic box {BOX[0]}a x {BOX[1]}a x {BOX[2]}a, gap from {GAP0}a, "
            "F = 6 pi mu a 1e-3, rho_s/rho = 2.5, nu = nu_production(a), calibrated input radius, roma3, "
            "n_iter 3, warm start, float64; lambda = F/(6 pi mu a U), U = half the closing rate, "
            "per-step values averaged in log-bins around s_over_a",
            "a,s_over_a,lambda_ibm,lambda_exact"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(head + lines) + "\n")
    print(f"wrote {args.out}")


def compare(radii, runs, exact, prefactors=("none", "calibrated", "classical", "seed")):
    """Markdown table: per radius and s/a, lambda_exact and lambda of each prefactor (and / exact)."""
    print("| a | s/a | lambda_exact | " + " | ".join(f"{p} (/exact)" for p in prefactors) + " |")
    print("|---|---|---|" + "---|" * len(prefactors))
    for a in radii:
        lam = [binned(run(a, runs, p), GRID) for p in prefactors]
        for k, sa in enumerate(GRID):
            cells = " | ".join(f"{v[k]:.2f} ({v[k] / exact[k]:.2f})" for v in lam)
            print(f"| {a:g} | {sa:.4f} | {exact[k]:.3f} | {cells} |")


if __name__ == "__main__":
    main()
