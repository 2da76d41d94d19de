#!/usr/bin/env python
"""Regenerate the hydrodynamic-radius table of the IBM spheres (Ladd calibration).

For every radius a (the wanted hydrodynamic radius, lattice units) and viscosity nu, finds the
input radius of the IBM sphere whose drag in a periodic simple cubic array (side L = 4a, body force
on all nodes) matches the Sangani-Acrivos drag of a sphere of radius a; see solver/ibm/calibration.py.

    python scripts/calibrate_radius.py --radii 3 4 6 8 12 --out solver/data/hydrodynamic_radius.json

Without --nu, each radius is calibrated at nu = 0.807, 1.614, 3.228 and at its own production nu
(1.61377 a / 6) when that lies between. Set NUMBA_NUM_THREADS to share the machine.
"""
import argparse
import json
import sys
import time
from pathlib import Path

from solver.ibm import calibration
from solver.ibm import ibm


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--radii", type=float, nargs="+", default=[3, 4, 6, 8, 12],
                   help="hydrodynamic radii to calibrate (lattice units)")
    p.add_argument("--nu", type=float, nargs="+", default=None,
                   help="viscosities (lattice units) for all radii; default: the built-in grid")
    p.add_argument("--out", type=Path, default=calibration.TABLE_PATH, help="output JSON file")
    p.add_argument("--kernel", choices=ibm.KERNELS, default=ibm.KERNEL_DEFAULT)
    p.add_argument("--retraction", type=float, default=ibm.RETRACTION_DEFAULT)
    p.add_argument("--n-iter", type=int, default=ibm.N_ITER_DEFAULT,
                   help="forcing passes of the production IBM (matters only with --no-warm-start)")
    p.add_argument("--no-warm-start", action="store_true", help="calibrate the IBM without warm start")
    p.add_argument("--n-iter-runs", type=int, default=calibration.CALIBRATION_N_ITER,
                   help="forcing passes per step in the warm-started calibration runs")
    p.add_argument("--box-factor", type=float, default=calibration.BOX_FACTOR, help="L = round(factor a)")
    p.add_argument("--tol", type=float, default=1e-5, help="steady-state tolerance of each run")
    p.add_argument("--tol-radius", type=float, default=1e-3, help="tolerance on a_h - a")
    args = p.parse_args(argv)

    settings = dict(kernel=args.kernel, retraction=args.retraction, n_iter=args.n_iter,
                    warm_start=not args.no_warm_start)
    t0 = time.perf_counter()

    def log(r):
        print(f"  a_input = {r.a_input:.5f}  L = {r.L}  nu = {r.nu:.5g}  ->  a_h = {r.a_h:.5f}  "
              f"(K = {r.K:.5f}, {r.steps} steps, converged {r.converged}, "
              f"{time.perf_counter() - t0:.0f} s)", flush=True)

    table = calibration.build_table(args.radii, args.nu, settings=settings, box_factor=args.box_factor,
                                    tol=args.tol, tol_radius=args.tol_radius,
                                    n_iter_runs=args.n_iter_runs, log=log)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(table, fh, indent=1)
        fh.write("\n")
    print(f"{'a':>5} {'nu':>9} {'a_input':>9} {'offset':>8}")
    for e in table["entries"]:
        print(f"{e['a']:5g} {e['nu']:9.5f} {e['a_input']:9.5f} {e['offset']:8.5f}")
    print(f"wrote {args.out} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
