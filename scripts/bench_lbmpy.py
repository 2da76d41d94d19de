"""Side-by-side speed check against lbmpy's generated C (the brief's "lbmpy class" bar).

Not a project dependency: install it beside the project first (``pip install lbmpy``; it needs a
C compiler). The lbmpy kernel is the same physics as ``solver.kernels``: D3Q19, TRT with
relaxation rate 1/(3 nu + 1/2) and magic parameter 3/16 (lbmpy's default for TRT), Guo forcing,
two-array stream-pull-collide, structure-of-arrays layout (x fastest), AVX intrinsics and OpenMP.
Only its kernel is timed (no ghost-layer exchange, no walls), while the project's figure is a
whole step (walls and periodic wrap included), so the comparison favours lbmpy.

The two are run alternately, ``--rounds`` times, with the STREAM triad measured in each round,
because the machine's bandwidth moves by tens of percent from minute to minute::

    python scripts/bench_lbmpy.py --precision float64 --threads 2 --rounds 5 --json lbmpy.json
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
    p.add_argument("--json")
    args = p.parse_args(argv)
    import numba
    numba.set_num_threads(args.threads)
    grid = bench.parse_grid(args.grid)
    step, A, B = lbmpy_kernel(grid, args.precision, args.threads, args.nontemporal)
    records = []
    for r in range(args.rounds):
        bw = bench.triad_bandwidth()
        ours = float(np.median(bench.fluid_mlups(grid, args.precision, args.threads)))
        theirs = lbmpy_mlups(step, A, B, grid)
        rec = {"round": r, "lbmpy_nontemporal": args.nontemporal, "grid": args.grid, "precision": args.precision, "threads": args.threads,
               "triad_GBps": bw / 1e9, "mlups": ours, "lbmpy_kernel_mlups": theirs, "ratio": ours / theirs}
        records.append(rec)
        print(f"round {r}: triad {bw / 1e9:5.1f} GB/s  aggloforce whole step {ours:6.1f} MLUPS  "
              f"lbmpy kernel {theirs:6.1f} MLUPS  ratio {ours / theirs:.2f}", flush=True)
    med = {k: float(np.median([x[k] for x in records])) for k in ("mlups", "lbmpy_kernel_mlups", "ratio", "triad_GBps")}
    print(f"median: aggloforce {med['mlups']:.1f}, lbmpy kernel {med['lbmpy_kernel_mlups']:.1f}, "
          f"ratio {med['ratio']:.2f}, triad {med['triad_GBps']:.1f} GB/s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(records, fh, indent=1)


if __name__ == "__main__":
    main()
