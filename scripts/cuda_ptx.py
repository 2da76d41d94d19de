"""Compile every device kernel of ``solver/cuda/kernels.py`` (the fluid) and ``solver/cuda/coupling.py``
(the immersed boundaries) to PTX with numba-cuda, without a GPU.

The simulator runs the kernels as Python and types nothing, so a kernel that the CUDA target
cannot compile (an unsupported construct, a float64 constant in the float32 kernel) passes the
simulator tests. This compiles each kernel, for both population dtypes, with the argument types
``DeviceFluid`` passes, for compute capability ``--cc`` (default 9.0, Hopper), and reports per kernel
the PTX size, its global loads, local-memory use and, for float32, the float64 instructions
(none but in the moment sums, which are float64 as on the CPU; none and no local memory in the
stream-collide kernel, or it fails; the coupling works in float64 as the CPU's does). Needs numba-cuda with its NVVM (``pip install -e ".[cuda]"``); exits 1 on
any failure, 2 when numba-cuda or NVVM is missing.

    python scripts/cuda_ptx.py [--cc 9.0] [--out DIR]
"""
import argparse
import os
import sys
from types import SimpleNamespace

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

F64_OPS = ("add.f64", "sub.f64", "mul.f64", "fma.rn.f64", "div.rn.f64", "cvt.f64")
#: the kernels that sum moments in float64 whatever the population dtype (as the CPU's do)
FLOAT64_SUMS = ("moments", "second_moments", "row_summary", "link_momentum")


def signatures(dtype):
    """{name: (python function, argument types)} of every kernel for populations of ``dtype``."""
    import numpy as np
    from numba import typeof
    from numba.core import types
    from solver.cuda import kernels as K

    def a(dt, nd=1):
        return typeof(np.zeros((2,) * nd, dtype=dt))

    i64, b1 = types.int64, types.boolean
    T, T2, IX, U8, D, D2 = a(dtype), a(dtype, 2), a(np.int64), a(np.uint8), a(np.float64), a(np.float64, 2)
    return {
        "stream_collide": (K.for_dtype(dtype).stream_collide.py_func, (T, T, U8, U8, IX, IX, i64, T, i64, i64, i64)),
        "fill_links": (K.fill_links.py_func, (T, i64, IX, IX, IX, T, IX, b1)),
        "copy_rows": (K.copy_rows.py_func, (T, i64, IX, IX, IX)),
        "moments": (K.moments.py_func, (T, IX, i64, i64, IX, D2, D2)),
        "second_moments": (K.second_moments.py_func, (T, IX, i64, i64, IX, D2, D2)),
        "gather_populations": (K.gather_populations.py_func, (T, IX, i64, i64, IX, IX, T2)),
        "row_summary": (K.row_summary.py_func, (T, IX, i64, i64, i64, i64, U8, D2, D, a(np.float64, 3))),
        "link_momentum": (K.link_momentum.py_func, (T, i64, IX, IX, IX, D, IX, b1, D2, D, D)),
        "scatter_force": (K.scatter_force.py_func, (T, U8, i64, IX, T2)),
        "clear_force": (K.clear_force.py_func, (T, U8, i64, IX)),
        "copy_array": (K.copy_array.py_func, (T, T)),
    }


def coupling_signatures(dtype):
    """{name: (python function, argument types)} of every kernel of ``solver.cuda.coupling`` for
    populations of ``dtype``, with the argument types ``DeviceIBM`` passes (the IBM's arrays are
    float64 whatever the populations)."""
    import numpy as np
    from numba import typeof
    from numba.core import types
    from solver.cuda import coupling as C

    def a(dt, nd=1):
        return typeof(np.zeros((2,) * nd, dtype=dt))

    i64, f64, b1 = types.int64, types.float64, types.boolean
    T, I1, I2, U8 = a(dtype), a(np.int64), a(np.int64, 2), a(np.uint8)
    D, D2, D3 = a(np.float64), a(np.float64, 2), a(np.float64, 3)
    bodies = (I1, D2, D, D3, D2, D2)  # sphere -> agglomerate, arms, mass, inverse inertia, end velocities
    sigs = {
        "box_nodes": (I2, i64, I1, I1, i64, i64, i64, T, I1, i64, D2, U8, D, I2, D2, D2, D, U8),
        "inner_cells": (D2, I2, i64, f64, I2, D2, D, D2, D, D2, D2, D, D),
        "marker_stencils": (D2, I2, i64, i64, D2, I2, D2, D, b1, D2, I1, D, D, D, D2),
        "start_loads": (I1, I1, b1, b1, D2, D2, D2, D2, D3) + bodies,
        "interpolate": (i64, i64, D2, I2, D2, D2, I1, b1, D2, D2, I1, D2, D2, D2, b1, D2, D),
        "solve_sums": (D2, D2, D, D, f64, b1, D2, D2),
        "solve_bodies": (i64, I1, I1, D2, D, D3, D3, D2, D2, D2),
        "marker_forces": (D2, b1, b1, D, D2, I1, D2, D2, D2, D2, D2),
        "force_sums": (D2, D2, D2),
        "spread": (i64, i64, i64, i64, I2, D2, I1, f64, D2, D2),
        "inner_share": (D2, I2, i64, I2, D2, D2, D2, D, D2),
        "apply_loads": (I1, I1, b1, b1, D2, D2, D2, f64, D3) + bodies,
        "node_force": (i64, i64, I2, U8, D2, D2, D, T),
        "clear_boxes": (i64, i64, i64, I2, T, U8),
    }
    return {f"coupling.{k}": (getattr(C, k).py_func, v) for k, v in sigs.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cc", default="9.0", help="compute capability MAJOR.MINOR")
    ap.add_argument("--out", default=None, help="write each kernel's PTX into this folder")
    args = ap.parse_args(argv)
    cc = tuple(int(v) for v in args.cc.split("."))
    os.environ.pop("NUMBA_ENABLE_CUDASIM", None)
    try:
        from numba import cuda
        import numba.cuda.dispatcher as dispatcher
        if getattr(cuda, "implementation", "") != "NVIDIA":
            raise ImportError("numba.cuda is not numba-cuda")
    except ImportError as err:
        print(f"numba-cuda is missing ({err}): pip install -e \".[cuda]\"", file=sys.stderr)
        return 2
    if not cuda.is_available():
        # device functions are compiled for the current device's compute capability: without a
        # GPU, name the one asked for
        dispatcher.get_current_device = lambda: SimpleNamespace(compute_capability=cc)
    import numpy as np
    failed = 0
    for dtype in (np.float64, np.float32):
        for name, (fn, sig) in {**signatures(dtype), **coupling_signatures(dtype)}.items():
            label = f"{name}[{np.dtype(dtype)}]"
            try:
                ptx, _ = cuda.compile_ptx(fn, sig, cc=cc)
            except Exception as err:
                msg = str(err)
                if "NVVM" in msg or "libnvvm" in msg:
                    print(f"NVVM is missing ({msg.splitlines()[0]}): pip install -e \".[cuda]\"", file=sys.stderr)
                    return 2
                failed += 1
                print(f"{label}: FAILED {type(err).__name__}: {msg[:2000]}")
                continue
            f64 = sum(ptx.count(op) for op in F64_OPS) if dtype == np.float32 else None
            bad = (f64 and name not in FLOAT64_SUMS and not name.startswith("coupling.")) or (".local" in ptx and name == "stream_collide")
            failed += bool(bad)
            print(f"{label}: {len(ptx)} chars, {ptx.count('ld.global')} global loads, "
                  f"local memory {'yes' if '.local' in ptx else 'no'}"
                  + ("" if f64 is None else f", float64 instructions {f64}") + (" FAILED" if bad else ""))
            if args.out:
                os.makedirs(args.out, exist_ok=True)
                with open(os.path.join(args.out, f"{name}_{np.dtype(dtype)}.ptx"), "w") as fh:
                    fh.write(ptx)
    print("all kernels compiled" if not failed else f"{failed} kernel(s) failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
