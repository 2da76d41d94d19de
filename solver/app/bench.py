"""Benchmark of the fluid step: lattice updates per second (MLUPS) against a memory-bandwidth
roofline measured in the same run.

A whole time step is timed (bounce-back and periodic work included). The roofline is the
measured STREAM-triad bandwidth divided by the bytes one lattice update must move with two-array
streaming: 19 populations read and written, 152 B in float32 and 304 B in float64 (the in-place AA
streaming of the solver moves the same bytes, without write-allocate traffic).
"""
import json
import platform
import statistics
import time

import numba
import numpy as np
from numba import prange

from ..lbm import collision
from ..lbm import fluid
from ..lbm import geometry
from .. import jit

BYTES_PER_UPDATE = {"float32": 152, "float64": 304}


@jit.parallel
def _triad(a, b, c, s):
    for i in prange(a.size):
        a[i] = b[i] + s * c[i]


def triad_bandwidth(n=40_000_000, repeats=7):
    """Median STREAM-triad bandwidth (bytes/s) over arrays of ``n`` float64 (beyond cache)."""
    a, b, c = np.zeros(n), np.ones(n), np.full(n, 2.0)
    _triad(a, b, c, 3.0)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        _triad(a, b, c, 3.0)
        times.append(time.perf_counter() - t)
    return 3 * 8 * n / statistics.median(times)


def parse_grid(text):
    """'240x120x120' -> (nx, ny, nz)."""
    try:
        nx, ny, nz = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--grid {text!r} is not of the form NXxNYxNZ (e.g. 240x120x120)") from None
    if min(nx, ny, nz) < 2:
        raise ValueError(f"--grid {text!r}: each size must be >= 2")
    return nx, ny, nz


def fluid_mlups(grid, precision, threads, steps=10, repeats=5, nu=1.614):
    """Median MLUPS of whole fluid steps on a channel of ``grid`` (nx, ny, nz) fluid nodes."""
    numba.set_num_threads(threads)
    geo = geometry.Geometry(*grid, periodic=(True, False, False))
    fl = fluid.Fluid(geo, collision.rates(nu), (1e-5, 0.0, 0.0), np.dtype(precision))
    fl.run(2)  # compile and warm up
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        fl.run(steps)
        runs.append(steps * geo.fluid_count / (time.perf_counter() - t) / 1e6)
    return runs


def run(grids, precisions, threads_list, steps=10, repeats=5):
    """All combinations; returns a list of records."""
    bw = triad_bandwidth()
    records = []
    for grid in grids:
        for precision in precisions:
            for threads in threads_list:
                runs = fluid_mlups(grid, precision, threads, steps, repeats)
                roof = bw / BYTES_PER_UPDATE[precision]
                med = statistics.median(runs)
                records.append(dict(
                    grid="x".join(map(str, grid)), precision=precision, threads=threads, mlups=med,
                    mlups_runs=runs, roofline_mlups=roof / 1e6, roofline_share=med * 1e6 / roof,
                    triad_GBs=bw / 1e9, steps=steps, repeats=repeats, machine=platform.processor() or platform.machine(),
                ))
    return records


def report(records):
    lines = [f"{'grid':>12} {'precision':>9} {'threads':>7} {'MLUPS':>8} {'roofline':>9} {'share':>6}"]
    for r in records:
        lines.append(f"{r['grid']:>12} {r['precision']:>9} {r['threads']:>7} {r['mlups']:8.1f} "
                     f"{r['roofline_mlups']:9.1f} {100 * r['roofline_share']:5.0f}%")
    lines.append(f"STREAM triad {records[0]['triad_GBs']:.1f} GB/s (median); MLUPS: median of "
                 f"{records[0]['repeats']} x {records[0]['steps']} whole steps")
    return "\n".join(lines)


def save(records, path):
    with open(path, "w") as fh:
        json.dump(records, fh, indent=2)
