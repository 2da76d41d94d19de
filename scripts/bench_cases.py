"""Solver time of study cases with two checkouts, side by side: each case of the default study
(``config/config.yaml``, its resolved case as the workflow writes it) runs ``--steps`` time steps
through the CLI (``python -m solver run --stop-after-steps``) with checkout A and with checkout
B, in rounds that alternate which goes first, one run at a time; the solver time is the time
loop's own wall time (``wall_time_s`` of the netCDF: set-up and start-up left out; a first run of
5 steps per case and checkout fills the numba caches).
Prints, per case, the median and range over the rounds of each checkout's time and of the
per-round ratio B / A.

    python scripts/bench_cases.py --a-dir /path/to/baseline --b-dir . --steps 3000 --rounds 2 \\
        --threads 1 --case quadruplet,0.093,0 --case doublet,0.062,0.2 --case triplet,0.031,0.3

The cases are built from this checkout's ``config/config.yaml`` and ``workflow/scripts/study.py``
(the same files for both checkouts: a case that one of them cannot read stops the script). Run
nothing else on the machine meanwhile.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def case_files(points, out_dir):
    """{name: path} of the resolved case YAML of each study point (as ``workflow/rules/simulate.smk``
    writes them: ``study.case_text`` of the case built by ``solver.case.settings``)."""
    import yaml

    sys.path.insert(0, ROOT)
    sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
    import study
    from solver.case import settings

    with open(os.path.join(ROOT, "config", "config.yaml")) as fh:
        config = yaml.safe_load(fh)
    files = {}
    for point in points:
        raw, _ = study.point_case(config, point)
        name = study.case_id(*point)
        path = os.path.join(out_dir, f"{name}.yaml")
        with open(path, "w") as fh:
            fh.write(study.case_text(settings.from_case(raw).case))
        files[name] = path
    return files


def solver_time(checkout, case, steps, threads, out):
    """Run ``case`` for ``steps`` steps with the ``solver`` of ``checkout``; its ``wall_time_s``."""
    import xarray as xr

    env = dict(os.environ, PYTHONPATH=os.path.abspath(checkout))
    for p in (out, out + ".ckpt.npz"):
        if os.path.exists(p):
            os.remove(p)
    cmd = [sys.executable, "-m", "solver", "run", case, "--out", out, "--threads", str(threads),
           "--stop-after-steps", str(steps)]
    subprocess.run(cmd, check=True, env=env, cwd=checkout, stdout=subprocess.DEVNULL)
    path = out if os.path.exists(out) else out.replace(".nc", ".part.nc")
    with xr.open_dataset(path) as ds:
        return float(ds.attrs["wall_time_s"])


def parse_point(text):
    """'quadruplet,0.093,0' -> ('quadruplet', 0.093, 0.0)."""
    try:
        agg, phi, h = text.split(",")
        return agg.strip(), float(phi), float(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--case {text!r} is not of the form agglomerate,phi,h_over_H") from None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a-dir", required=True, help="checkout A (the baseline)")
    ap.add_argument("--b-dir", required=True, help="checkout B (the change)")
    ap.add_argument("--case", type=parse_point, action="append", required=True,
                    help="a study point agglomerate,phi,h_over_H (repeat for more)")
    ap.add_argument("--steps", type=int, default=3000, help="time steps of each run (>= 1)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds, each running every case with A and B (>= 1)")
    ap.add_argument("--threads", type=int, default=1, help="numba threads of each run (the study's: 1)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.steps < 1 or args.rounds < 1:
        ap.error(f"--steps {args.steps} and --rounds {args.rounds} must be >= 1")
    tmp = tempfile.mkdtemp(prefix="bench_cases_")
    files = case_files(args.case, tmp)
    times = {name: {"A": [], "B": []} for name in files}
    for name, path in files.items():  # fill both checkouts' numba caches (compilation is not solver time)
        for d in (args.a_dir, args.b_dir):
            solver_time(d, path, 5, args.threads, os.path.join(tmp, f"{name}_warm.nc"))
    for r in range(args.rounds):
        for name, path in files.items():
            for who in (("A", "B") if r % 2 == 0 else ("B", "A")):
                d = args.a_dir if who == "A" else args.b_dir
                t = solver_time(d, path, args.steps, args.threads, os.path.join(tmp, f"{name}_{who}.nc"))
                times[name][who].append(t)
                print(f"round {r + 1} {name} {who}: {t:.1f} s", flush=True)
    out = {}
    print(f"\nsolver time of {args.steps} steps, {args.threads} thread(s): median (range) over {args.rounds} rounds")
    for name, t in times.items():
        q = [b / a for a, b in zip(t["A"], t["B"])]
        out[name] = dict(A=t["A"], B=t["B"], ratio=q)
        print(f"  {name:<28} A {statistics.median(t['A']):7.1f} s ({min(t['A']):.1f}-{max(t['A']):.1f})   "
              f"B {statistics.median(t['B']):7.1f} s ({min(t['B']):.1f}-{max(t['B']):.1f})   "
              f"B/A {statistics.median(q):.3f} ({min(q):.3f}-{max(q):.3f})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(a_dir=os.path.abspath(args.a_dir), b_dir=os.path.abspath(args.b_dir), steps=args.steps,
                           threads=args.threads, cases=out), fh, indent=1)
    return out


if __name__ == "__main__":
    main()
