"""The device check of the GPU backend (issue 21): one prepared run on a machine with a GPU that
writes every figure of docs/performance-gpu.md to one JSON file, with the card that gave it.

1. ``bandwidth``: the device and its measured copy bandwidth, bytes read + written per second, of
   a device-to-device copy (cudaMemcpy) and of a numba copy kernel, over ``--copy-mib`` MiB.
2. ``fluid``: the fluid step of ``solver.cuda.fluid.DeviceFluid`` (whole steps: bounce-back and
   periodic copies included) in MLUPS on ``--grid`` (default the paper's channel 240x120x120 with
   a ridge of h = 0.2 H, w = L/10) for each ``--blocks`` threads per block along x, and the effective
   bandwidth (``solver.app.bench.BYTES_PER_UPDATE``: 152 B per update in float32) over the measured
   copy bandwidth; target >= 70 %.
3. ``coupled``: at a = 6, quadruplets phi = 0.093 (the case of ``scripts/bench_coupling.py``, built
   through ``solver.run.loop.CaseRun`` with ``backend: cuda``: the fluid, the immersed boundaries
   and the body solves on the device, the contacts and the time integration on the host): the
   median coupled step over the median fluid-only step (target <= 1.5), with the immersed
   boundaries' part (:func:`measure_coupled`).
4. ``profile``: one case of config/paper.yaml (quadruplet, phi 0.093, h/H 0.2) with ``backend:
   cuda`` for ``--shear-times`` shear times of coupled steps (the time loop's ``CaseRun.advance``,
   samples left out): steps per second, and the paper's 27-case study estimated at that rate;
   target <= 6 h.

``--simulator`` runs 1 and 2 on numba's CUDA simulator on a tiny grid: a test of the script, not a
measurement (:func:`measure_coupled` is tested on the CPU backend).

    python scripts/gpu_check.py --out gpu_check.json            # all four, ~5 min on an H100
    python scripts/gpu_check.py --out t.json --simulator --parts bandwidth,fluid
"""
import argparse
import json
import os
import platform
import statistics
import sys
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

PARTS = ("bandwidth", "fluid", "coupled", "profile")
#: the paper's study (config/paper.yaml): a = 6, 1320 steps per 1/gamma_w, 50 + 150 shear times
PAPER_CONFIG = os.path.join(ROOT, "config", "paper.yaml")
PAPER_POINT = ("quadruplet", 0.093, 0.2)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="JSON file of the results")
    ap.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated subset of {','.join(PARTS)}")
    ap.add_argument("--precision", default="float32", choices=["float32", "float64"])
    ap.add_argument("--grid", default="240x120x120", help="fluid grid NXxNYxNZ of part 2 (ridge h = 0.2 NZ)")
    ap.add_argument("--blocks", default="32,64,128,256", help="threads per block along x tried in part 2")
    ap.add_argument("--steps", type=int, default=200, help="timed fluid steps per repeat (part 2)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--copy-mib", type=float, default=2048, help="size of the copied array in MiB (part 1)")
    ap.add_argument("--coupled-steps", type=int, default=50, help="timed steps of each kind (part 3)")
    ap.add_argument("--shear-times", type=float, default=0.5, help="shear times of the paper case (part 4)")
    ap.add_argument("--simulator", action="store_true",
                    help="numba's CUDA simulator on a tiny grid (a test of the script: no figures)")
    args = ap.parse_args(argv)
    args.parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    bad = [p for p in args.parts if p not in PARTS]
    if bad:
        ap.error(f"--parts: {', '.join(bad)} not in {', '.join(PARTS)}")
    try:
        args.blocks = [int(b) for b in args.blocks.split(",")]
    except ValueError:
        ap.error(f"--blocks {args.blocks!r}: comma-separated integers")
    if args.simulator:
        if set(args.parts) - {"bandwidth", "fluid"}:
            ap.error("--simulator runs only the parts bandwidth and fluid (the coupled cases are far too large)")
        args.grid, args.blocks, args.steps, args.repeats, args.copy_mib = "6x6x8", [4, 8], 2, 1, 1 / 256
    from solver.app.bench import parse_grid
    try:
        args.grid = parse_grid(args.grid)
    except ValueError as err:
        ap.error(str(err))
    return args


def _timed(fn, repeats, sync):
    """Wall times (s) of ``repeats`` calls of ``fn`` after one untimed call, each synchronised."""
    fn()
    sync()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        sync()
        out.append(time.perf_counter() - t)
    return out


def device_info(cuda):
    from solver import cuda as backend
    info = dict(backend=backend.available(), host=platform.node(), python=platform.python_version())
    if not backend.simulated():
        dev = cuda.get_current_device()
        free, total = cuda.current_context().get_memory_info()
        info.update(name=str(dev.name.decode() if isinstance(dev.name, bytes) else dev.name),
                    compute_capability=list(dev.compute_capability), memory_bytes=int(total),
                    multiprocessors=int(dev.MULTIPROCESSOR_COUNT))
    import numba
    info["numba"] = numba.__version__
    try:
        from importlib.metadata import version
        info["numba_cuda"] = version("numba-cuda")
    except Exception:
        info["numba_cuda"] = None
    return info


def bandwidth(cuda, args):
    """Copy bandwidth (bytes read + written per second), medians over the repeats."""
    import numpy as np
    from solver.cuda.kernels import copy_array

    n = int(args.copy_mib * (1 << 20)) // 4
    a = cuda.to_device(np.ones(n, dtype=np.float32))
    b = cuda.device_array_like(a)
    t_memcpy = _timed(lambda: b.copy_to_device(a), args.repeats, cuda.synchronize)
    t_kernel = _timed(lambda: copy_array[(n + 255) // 256, 256](b, a), args.repeats, cuda.synchronize)
    moved = 2 * 4 * n
    rec = dict(bytes=moved, memcpy_Bps=moved / statistics.median(t_memcpy),
               kernel_Bps=moved / statistics.median(t_kernel))
    rec["copy_Bps"] = max(rec["memcpy_Bps"], rec["kernel_Bps"])
    return rec


def fluid(cuda, args, copy_Bps):
    """MLUPS of whole fluid steps per block size, and the fraction of the copy bandwidth."""
    import numpy as np
    from solver.app.bench import BYTES_PER_UPDATE
    from solver.cuda.fluid import DeviceFluid
    from solver.lbm import collision, geometry

    nx, ny, nz = args.grid
    h, w = max(1, int(round(0.2 * nz))), max(1, nx // 10)  # a ridge of h = 0.2 H, w = L / 10 at x = L / 2
    geo = geometry.Geometry(nx, ny, nz, (True, False, False), geometry.Ridge(h, (nx - w) // 2, (nx + w) // 2))
    out = dict(grid=list(args.grid), fluid_nodes=geo.fluid_count, precision=args.precision,
               bytes_per_update=BYTES_PER_UPDATE[args.precision], runs=[])
    for block in args.blocks:
        fl = DeviceFluid(geo, collision.rates(1.614), (1e-5, 0.0, 0.0), np.dtype(args.precision), block=block)
        times = _timed(lambda: fl.run(args.steps), args.repeats, fl.synchronize)
        mlups = args.steps * geo.fluid_count / statistics.median(times) / 1e6
        rec = dict(block=block, mlups=mlups, mlups_runs=[args.steps * geo.fluid_count / t / 1e6 for t in times])
        if copy_Bps:
            rec["fraction_of_copy_bandwidth"] = mlups * 1e6 * BYTES_PER_UPDATE[args.precision] / copy_Bps
        out["runs"].append(rec)
        fl = None  # free the device arrays before the next block size
    best = max(out["runs"], key=lambda r: r["mlups"])
    out.update(best_block=best["block"], mlups=best["mlups"], fraction_of_copy_bandwidth=best.get("fraction_of_copy_bandwidth"))
    return out


def measure_coupled(cr, steps, sync):
    """Median wall times (s) of the fluid-only step, the coupled step (``Suspension.step``) and its
    immersed-boundary part (``forces_for``, synchronised before and after) of ``CaseRun`` ``cr``
    on any backend (``sync``: wait for its device), after a few untimed coupled steps."""
    fl, sp = cr.fluid, cr.susp
    for _ in range(3):
        sp.step()
    sync()
    t_fluid = _timed(lambda: fl.step(None), steps, sync)
    t_ibm = []
    ib = sp.ibm
    untimed = ib.forces_for

    def timed(*a, **k):
        sync()
        t0 = time.perf_counter()
        out = untimed(*a, **k)
        sync()
        t_ibm.append(time.perf_counter() - t0)
        return out

    ib.forces_for = timed
    try:
        t_coupled = _timed(sp.step, steps, sync)
    finally:
        del ib.forces_for  # the class's method again
    f, c, i = statistics.median(t_fluid), statistics.median(t_coupled), statistics.median(t_ibm[1:])
    return dict(fluid_step_s=f, coupled_step_s=c, ibm_s=i, ratio=c / f, ibm_over_fluid=i / f)


def coupled(cuda, args):
    """Median coupled step over the median fluid-only step at a = 6, quadruplets phi = 0.093, with
    everything of the step on the device but the contacts and the time integration."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import bench_coupling
    ns = argparse.Namespace(a=6.0, steps_per_shear_time=None, mach=None, kind="quadruplet", phi=0.093,
                            precision=args.precision, seed=1, n_iter=1, backend="cuda")
    cr = bench_coupling.build(ns)
    rec = measure_coupled(cr, args.coupled_steps, cr.fluid.synchronize)
    rec.update(spheres=int(cr.susp.bodies.r.shape[0]), markers_per_sphere=int(cr.susp.ibm.n_markers),
               fluid_nodes=cr.geometry.fluid_count, immersed_boundaries=type(cr.susp.ibm).__name__)
    return rec


def profile(cuda, args):
    """Steps per second of one paper-profile case, and the study estimated from it."""
    import yaml
    sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
    import study
    from solver.case import schema as case_mod
    from solver.run import loop as run_mod
    import tempfile
    with open(PAPER_CONFIG) as fh:
        config = yaml.safe_load(fh)
    raw, _ = study.point_case(config, PAPER_POINT)
    raw["backend"] = "cuda"
    case = case_mod.validate(raw)
    cr = run_mod.CaseRun(case, os.path.join(tempfile.mkdtemp(prefix="gpu_check_"), "case.nc"))
    cr.initialise()
    n = max(1, int(round(args.shear_times * cr.T)))
    for _ in range(10):
        cr.advance()
    cr.fluid.synchronize()
    t = time.perf_counter()
    for _ in range(n):
        cr.advance()
    cr.fluid.synchronize()
    rate = n / (time.perf_counter() - t)
    cases = study.study_cases(config)
    total_steps = 0
    for raw_c, _ in cases.values():
        c = case_mod.validate(raw_c)
        T = c["resolution"]["steps_per_shear_time"]
        total_steps += int(round((c["time"]["spinup"] + c["time"]["stats"]) * T))
    return dict(case="_".join(map(str, PAPER_POINT)), steps_timed=n, steps_per_shear_time=cr.T, steps_per_s=rate,
                study_cases=len(cases), study_steps=total_steps, study_hours_at_this_rate=total_steps / rate / 3600)


def main(argv=None):
    args = parse_args(argv)
    if args.simulator:
        os.environ["NUMBA_ENABLE_CUDASIM"] = "1"
    from solver import cuda as backend
    result = dict(parts=args.parts, simulator=args.simulator, started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    try:
        backend.available()
    except backend.BackendError as err:
        result["error"] = str(err)
        _write(args.out, result)
        print(err, file=sys.stderr)
        return 2
    from numba import cuda
    result["device"] = device_info(cuda)
    print(f"device: {result['device']['backend']}", flush=True)
    copy_Bps = None
    for part in PARTS:
        if part not in args.parts:
            continue
        t = time.perf_counter()
        if part == "bandwidth":
            rec = bandwidth(cuda, args)
            copy_Bps = rec["copy_Bps"]
        elif part == "fluid":
            rec = fluid(cuda, args, copy_Bps)
        elif part == "coupled":
            rec = coupled(cuda, args)
        else:
            rec = profile(cuda, args)
        rec["wall_s"] = time.perf_counter() - t
        result[part] = rec
        _write(args.out, result)  # after each part: a run cut short keeps what it measured
        print(f"{part}: " + json.dumps({k: v for k, v in rec.items() if not isinstance(v, list)}), flush=True)
    return 0


def _write(path, result):
    tmp = f"{path}.tmp"
    with open(tmp, "w") as fh:
        json.dump(result, fh, indent=2)
    os.replace(tmp, path)


if __name__ == "__main__":
    sys.exit(main())
