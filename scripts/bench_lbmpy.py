"""Side-by-side speed check against lbmpy's generated C (the brief's "lbmpy class" bar).

Not a project dependency: install it beside the project first (``pip install lbmpy py-cpuinfo``;
it needs a C compiler; without ``py-cpuinfo`` pystencils finds no vector target on this CPU and
builds scalar code). The lbmpy kernel is the same physics as ``solver.lbm.kernels``: D3Q19, TRT with
relaxation rate 1/(3 nu + 1/2) and magic parameter 3/16 (lbmpy's default for TRT), Guo forcing,
two-array stream-pull-collide, structure-of-arrays layout (x fastest), SIMD intrinsics and OpenMP.

``--build data-handling`` (default) builds it the way lbmpy's own examples do, at its best: the
fields of ``pystencils.create_data_handling`` (shapes fixed at code generation) and
``lbmpy.create_lb_function``, run with ``dh.run_kernel`` and ``dh.swap``; ``--target`` picks the
vector instruction set (default: AVX-512 where the CPU has it). ``--build fields`` builds it on
fields of runtime shape over numpy arrays instead (``ps.fields`` and ``create_lb_update_rule``;
two thirds of the speed on the AMD machine of 2026-12-24). Only lbmpy's kernel is timed (no
ghost-layer exchange, no walls), while the project's figure is a whole step (walls and periodic
wrap included), so the comparison favours lbmpy.

The two are run alternately, ``--rounds`` times, with the STREAM triad measured in each round,
because the machine's bandwidth moves by tens of percent from minute to minute; each round also
gives the project's share of the triad roofline (``solver.app.bench``: the triad bandwidth over
152 B per update in float32, 304 B in float64)::

    pip install lbmpy py-cpuinfo
    python scripts/bench_lbmpy.py --precision float32 --threads 2 --rounds 5 --json lbmpy.json
"""
import argparse
import json
import time

import numpy as np

from solver.app import bench

NU = 1.614
F0 = 4.08e-5


def lbmpy_kernel(grid, precision, threads, nontemporal=False):
    """Compile lbmpy's TRT + Guo kernel for ``grid`` (interior) and return a callable step(A, B)
    together with two population arrays (x fastest, one ghost layer)."""
    import pystencils as ps
    from lbmpy import (ForceModel, LBMConfig, LBMOptimisation, LBStencil, Method, Stencil,
                       create_lb_update_rule)

    nx, ny, nz = grid
    src = ps.fields(f"src(19): {precision}[3D]", layout="fzyx")
    dst = ps.fields(f"dst(19): {precision}[3D]", layout="fzyx")
    config = LBMConfig(stencil=LBStencil(Stencil.D3Q19), method=Method.TRT,
                       relaxation_rate=1.0 / (3.0 * NU + 0.5), force=(F0, 0.0, 0.0),
                       force_model=ForceModel.GUO, compressible=False)
    rule = create_lb_update_rule(lbm_config=config, lbm_optimisation=LBMOptimisation(
        symbolic_field=src, symbolic_temporary_field=dst, cse_global=True))
    kc = ps.CreateKernelConfig(target=ps.Target.CurrentCPU, ghost_layers=1)
    kc.cpu.openmp.enable = True
    kc.cpu.openmp.num_threads = threads
    kc.cpu.vectorize.enable = True
    kc.cpu.vectorize.assume_inner_stride_one = True
    kc.cpu.vectorize.use_nontemporal_stores = nontemporal
    kernel = ps.create_kernel(rule, config=kc).compile()
    w = np.array([1 / 3] + [1 / 18] * 6 + [1 / 36] * 12, dtype=precision)

    def array():
        a = np.empty((19, nz + 2, ny + 2, nx + 2), dtype=precision).transpose(3, 2, 1, 0)
        a[...] = w
        return a

    return (lambda A, B: kernel(src=A, dst=B)), array(), array()


def lbmpy_data_handling_kernel(grid, precision, threads, target=None, nontemporal=False):
    """lbmpy's TRT + Guo kernel for ``grid`` (interior) as lbmpy's data handling builds it: two
    fields of ``create_data_handling`` (one ghost layer, structure of arrays) and
    ``create_lb_function``. Returns ``step()`` (one kernel call and the field swap) and the name
    of the vector target."""
    import pystencils as ps
    from lbmpy import ForceModel, LBMConfig, LBMOptimisation, LBStencil, Method, Stencil, create_lb_function

    if target is None:
        try:
            import cpuinfo
        except ImportError:
            raise SystemExit("error: --build data-handling needs py-cpuinfo to pick the vector target "
                             "(pip install py-cpuinfo), or give --target") from None
        target = "X86_AVX512" if "avx512f" in cpuinfo.get_cpu_info().get("flags", []) else "CurrentCPU"
    dh = ps.create_data_handling(domain_size=tuple(grid), periodicity=(True, False, False),
                                 default_target=ps.Target.CPU)
    src = dh.add_array("src", values_per_cell=19, dtype=precision)
    dst = dh.add_array_like("dst", "src")
    config = LBMConfig(stencil=LBStencil(Stencil.D3Q19), method=Method.TRT,
                       relaxation_rate=1.0 / (3.0 * NU + 0.5), force=(F0, 0.0, 0.0),
                       force_model=ForceModel.GUO, compressible=False)
    opt = LBMOptimisation(symbolic_field=src, symbolic_temporary_field=dst, cse_global=True)
    kc = ps.CreateKernelConfig(target=getattr(ps.Target, target))
    kc.cpu.openmp.enable = True
    kc.cpu.openmp.num_threads = threads
    kc.cpu.vectorize.enable = True
    kc.cpu.vectorize.assume_inner_stride_one = True
    kc.cpu.vectorize.use_nontemporal_stores = nontemporal
    kernel = create_lb_function(lbm_config=config, lbm_optimisation=opt, config=kc)
    w = np.array([1 / 3] + [1 / 18] * 6 + [1 / 36] * 12, dtype=precision)
    for name in ("src", "dst"):
        dh.cpu_arrays[name][...] = w

    def step():
        dh.run_kernel(kernel)
        dh.swap("src", "dst")

    return step, target


def lbmpy_step_mlups(step, grid, steps=10, repeats=5):
    """Median MLUPS of ``repeats`` timings of ``steps`` calls of ``step()``."""
    step()
    step()
    n = int(np.prod(grid))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        rates.append(n * steps / (time.perf_counter() - t0) / 1e6)
    return float(np.median(rates))


def lbmpy_mlups(step, A, B, grid, steps=10, repeats=5):
    """Median MLUPS of ``repeats`` timings of ``steps`` kernel calls (alternating the arrays)."""
    step(A, B)
    step(B, A)
    n = int(np.prod(grid))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(steps // 2):
            step(A, B)
            step(B, A)
        rates.append(n * 2 * (steps // 2) / (time.perf_counter() - t0) / 1e6)
    return float(np.median(rates))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grid", default="240x120x120")
    p.add_argument("--precision", choices=["float32", "float64"], default="float64")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--nontemporal", action="store_true", help="lbmpy with streaming (non-temporal) stores")
    p.add_argument("--build", choices=["data-handling", "fields"], default="data-handling",
                   help="how lbmpy's kernel is built (see the module docstring)")
    p.add_argument("--target", default=None, help="pystencils target of --build data-handling "
                   "(X86_AVX512, X86_AVX, CurrentCPU; default: AVX-512 where the CPU has it)")
    p.add_argument("--json")
    args = p.parse_args(argv)
    import numba
    numba.set_num_threads(args.threads)
    grid = bench.parse_grid(args.grid)
    if args.build == "data-handling":
        dh_step, target = lbmpy_data_handling_kernel(grid, args.precision, args.threads, args.target,
                                                     args.nontemporal)
        run_lbmpy = lambda: lbmpy_step_mlups(dh_step, grid)  # noqa: E731
    else:
        step, A, B = lbmpy_kernel(grid, args.precision, args.threads, args.nontemporal)
        target = "CurrentCPU"
        run_lbmpy = lambda: lbmpy_mlups(step, A, B, grid)  # noqa: E731
    per_update = bench.BYTES_PER_UPDATE[args.precision]
    records = []
    for r in range(args.rounds):
        bw = bench.triad_bandwidth()
        first_ours = r % 2 == 0  # alternate which goes first
        if first_ours:
            ours = float(np.median(bench.fluid_mlups(grid, args.precision, args.threads)))
            theirs = run_lbmpy()
        else:
            theirs = run_lbmpy()
            ours = float(np.median(bench.fluid_mlups(grid, args.precision, args.threads)))
        roof = bw / per_update / 1e6
        rec = {"round": r, "build": args.build, "target": target, "lbmpy_nontemporal": args.nontemporal,
               "grid": args.grid, "precision": args.precision, "threads": args.threads, "first": "aggloforce"
               if first_ours else "lbmpy", "triad_GBps": bw / 1e9, "roofline_mlups": roof, "mlups": ours,
               "lbmpy_kernel_mlups": theirs, "ratio": ours / theirs, "roofline_share": ours / roof,
               "lbmpy_roofline_share": theirs / roof}
        records.append(rec)
        print(f"round {r}: triad {bw / 1e9:5.1f} GB/s (roofline {roof:5.0f} MLUPS)  aggloforce whole step "
              f"{ours:6.1f} MLUPS ({ours / roof:.0%})  lbmpy kernel ({args.build}, {target}) {theirs:6.1f} MLUPS "
              f"({theirs / roof:.0%})  ratio {ours / theirs:.2f}", flush=True)
    keys = ("mlups", "lbmpy_kernel_mlups", "ratio", "triad_GBps", "roofline_share", "lbmpy_roofline_share")
    med = {k: float(np.median([x[k] for x in records])) for k in keys}
    rng = {k: (min(x[k] for x in records), max(x[k] for x in records)) for k in keys}
    print(f"median (range): aggloforce {med['mlups']:.1f} ({rng['mlups'][0]:.0f}-{rng['mlups'][1]:.0f}), "
          f"lbmpy kernel {med['lbmpy_kernel_mlups']:.1f} ({rng['lbmpy_kernel_mlups'][0]:.0f}-"
          f"{rng['lbmpy_kernel_mlups'][1]:.0f}), ratio {med['ratio']:.2f} ({rng['ratio'][0]:.2f}-{rng['ratio'][1]:.2f}), "
          f"triad {med['triad_GBps']:.1f} GB/s, roofline share {med['roofline_share']:.0%} (lbmpy "
          f"{med['lbmpy_roofline_share']:.0%})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(records, fh, indent=1)


if __name__ == "__main__":
    main()
