"""Command line: ``python -m solver run CASE.yaml --out OUT.nc``, ``units CASE.yaml``, ``warmup CASE.yaml...``,
``bench``."""
import argparse
import json
import logging
import os
import signal
import sys


def _threads(value):
    n = int(value)
    if n < 1:
        raise argparse.ArgumentTypeError(f"--threads {value}: must be >= 1")
    return n


def _set_threads(n):
    if n is None:
        return
    import numba

    if n > numba.config.NUMBA_NUM_THREADS:
        raise SystemExit(f"error: --threads {n} is outside the allowed range 1..{numba.config.NUMBA_NUM_THREADS}")
    numba.set_num_threads(n)


def cmd_run(args):
    from ..case import schema as case_mod
    from ..case import settings as settings_mod

    from .. import cuda as backends

    try:
        settings = settings_mod.load(args.case)
        if args.backend is not None:
            settings = settings_mod.with_overrides(settings, {"backend": args.backend})
        backends.check_backend(settings.backend)  # before any compute: numba-cuda and a GPU, or the simulator
    except case_mod.CaseError as err:
        print(f"error: {args.case}: {err}", file=sys.stderr)
        return 2
    except backends.BackendError as err:
        print(f"error: {args.case}: {err}", file=sys.stderr)
        return 2
    from ..run import loop as run_mod  # the kernels load only for a valid case
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        print(f"error: --out {args.out}: directory {out_dir} does not exist", file=sys.stderr)
        return 2
    _set_threads(args.threads)
    try:
        status = run_mod.run_case(settings, args.out, resume=args.resume, stop_after_steps=args.stop_after_steps)
    except case_mod.CaseError as err:
        print(f"error: {args.case}: {err}", file=sys.stderr)
        return 2
    except run_mod.SimulationError as err:
        print(f"error: run stopped: {err}\n(the output written so far is in {args.out}; "
              f"the last checkpoint is {args.out}.ckpt.npz)", file=sys.stderr)
        return 3
    print(f"{status}: {args.out}")
    if status.startswith("interrupted by "):  # a stop signal: checkpoint written, not done
        sig = getattr(signal, status.rsplit(" ", 1)[-1])
        print(f"{status}: checkpoint {args.out}.ckpt.npz written; rerun with --resume to continue",
              file=sys.stderr)
        return 128 + int(sig)
    return 0


def cmd_units(args):
    from ..case import schema as case_mod
    from ..case import cost
    from ..case import settings as settings_mod

    try:
        settings = settings_mod.load(args.case)
    except case_mod.CaseError as err:
        print(f"error: {args.case}: {err}", file=sys.stderr)
        return 2
    u = settings.units
    if u is None:
        print(f"error: {args.case}: scene {settings.scene} has no channel units (its scales are printed by `run`)",
              file=sys.stderr)
        return 2
    est = cost.estimate(settings)
    if args.json:
        print(json.dumps(dict(units=u.as_dict(), **est), indent=1))
        return 0
    print(f"lattice parameters of {args.case}:")
    print(u.table())
    print(f"  {'run length':<32}  {est['steps']} steps, {est['steps'] * est['nodes']:.3g} node updates, "
          f"{est['spheres']} spheres")
    print(f"  {'estimate':<32}  ~{est['memory_mb']} MB resident, ~{est['runtime_s_per_thread_estimate'] / 3600:.2g} "
          f"thread-hours")
    return 0


def cmd_warmup(args):
    import tempfile

    from ..case import schema as case_mod
    from ..run import loop as run_mod
    from ..case import settings as settings_mod

    try:
        cases = [settings_mod.load(p) for p in args.cases]
    except case_mod.CaseError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    _set_threads(args.threads)
    with tempfile.TemporaryDirectory() as d:
        done = run_mod.warmup(cases, d)
    for kind, precision, ridge in done:
        print(f"compiled: {kind}, {precision}, {'contraction' if ridge else 'uniform'}")
    return 0


def cmd_bench(args):
    from . import bench

    try:
        grids = [bench.parse_grid(g) for g in (args.grid or ["240x120x120", "120x60x60"])]
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    precisions = args.precision or ["float32", "float64"]
    threads = args.threads or [1, 2]
    for n in threads:
        _set_threads(n)
    records = bench.run(grids, precisions, threads, steps=args.steps, repeats=args.repeats)
    print(bench.report(records))
    if args.json:
        bench.save(records, args.json)
    return 0


def _knob(text):
    """KEY=VALUE with VALUE read as YAML (numbers, strings, null)."""
    import yaml

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--set {text!r}: expected KEY=VALUE")
    return key, yaml.safe_load(value)


def cmd_validate(args):
    import json

    from ..validation import runner

    knobs = dict(args.set or [])
    try:
        runner.knobs_for(args.problem, knobs)
    except runner.ProblemError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.threads:
        _set_threads(args.threads)
    rows = runner.run_problem(args.problem, knobs)
    for r in rows:
        print(f"{r['problem']}: {r['quantity']} = {r['measured']:.6g} (reference {r['reference']:.6g}, "
              f"error {r['error']:+.3%}), {r['wall_s']:.1f} s, {r['mlups']:.1f} MLUPS, {r['peak_rss_mb']:.0f} MB")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m solver", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run one case and write netCDF")
    r.add_argument("case", help="case YAML file")
    r.add_argument("--out", required=True, help="output netCDF file")
    r.add_argument("--resume", action="store_true", help="continue from OUT.ckpt.npz if it exists")
    r.add_argument("--threads", type=_threads, default=None, help="numba threads (default: all)")
    r.add_argument("--stop-after-steps", type=_threads, default=None, metavar="N",
                   help="stop after N steps, leaving a checkpoint (status 'interrupted')")
    r.add_argument("--backend", choices=("cpu", "cuda"), default=None,
                   help="where the fluid runs (overrides the case's `backend`; cuda needs the extra .[cuda] and a GPU)")
    r.set_defaults(fn=cmd_run)
    u = sub.add_parser("units", help="print the derived lattice parameters and the cost of a case")
    u.add_argument("case")
    u.add_argument("--json", action="store_true", help="print the parameters and the cost estimate as JSON")
    u.set_defaults(fn=cmd_units)
    w = sub.add_parser("warmup", help="compile every kernel the given cases use (tiny copies), then exit")
    w.add_argument("cases", nargs="+", help="case YAML files")
    w.add_argument("--threads", type=_threads, default=None, help="numba threads (default: all)")
    w.set_defaults(fn=cmd_warmup)
    b = sub.add_parser("bench", help="fluid-step benchmark (MLUPS and bandwidth roofline)")
    b.add_argument("--grid", action="append", help="NXxNYxNZ (repeatable; default 240x120x120 and 120x60x60)")
    b.add_argument("--precision", action="append", choices=["float32", "float64"])
    b.add_argument("--threads", action="append", type=_threads)
    b.add_argument("--steps", type=int, default=10)
    b.add_argument("--repeats", type=int, default=5)
    b.add_argument("--json", help="write the records as JSON")
    b.set_defaults(fn=cmd_bench)
    v = sub.add_parser("validate", help="run one reference problem of the speed-against-error study")
    v.add_argument("problem", help="duct | ridge | sc_drag | doublet_shear | approach | multiphase")
    v.add_argument("--set", action="append", type=_knob, metavar="KEY=VALUE", help="a knob (repeatable)")
    v.add_argument("--threads", type=_threads, default=None, help="numba threads (default: all)")
    v.add_argument("--json", help="write the records as JSON")
    v.set_defaults(fn=cmd_validate)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s", stream=sys.stderr)
    return args.fn(args)
