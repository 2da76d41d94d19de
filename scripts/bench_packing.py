"""Wall-clock time of the random initial packing (``solver.particles.packing.place``) on the paper's
channel: 89 quadruplets = 356 spheres at phi = 0.093 with a = 6 (channel 240 x 120 x 120), and the
same loading at a = 3 (120 x 60 x 60). One untimed call first compiles the kernels; then the median
of ``--repeats`` timed calls (each from its own seed) is printed per case.

    python scripts/bench_packing.py --repeats 5
"""
import argparse
import statistics
import time

import numpy as np

from solver.case import units
from solver.lbm import geometry
from solver.particles import packing
from solver.particles.surfaces import ContactGeometry

CASES = (("quadruplet", 0.093, 6.0), ("quadruplet", 0.093, 3.0))


def time_case(kind, phi, a, repeats):
    u = units.channel_units(resolution=units.Resolution(a=a))
    geo = geometry.channel(u)
    cg = ContactGeometry.from_lattice(geo)
    n, achieved = packing.count_for_fraction(phi, kind, a, geo.fluid_count)
    packing.place(kind, n, a, cg, np.random.default_rng(0))            # compile
    times = []
    for seed in range(1, repeats + 1):
        t = time.perf_counter()
        packing.place(kind, n, a, cg, np.random.default_rng(seed))
        times.append(time.perf_counter() - t)
    return n, achieved, (geo.nx, geo.ny, geo.nz), times


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    for kind, phi, a in CASES:
        n, achieved, dims, times = time_case(kind, phi, a, args.repeats)
        print(f"{kind} a = {a:g}, channel {dims[0]} x {dims[1]} x {dims[2]}: {n} agglomerates "
              f"({n * packing.rigid.NSPHERES[kind]} spheres, phi {achieved:.4f}): median "
              f"{statistics.median(times):.3f} s, min {min(times):.3f} s over {len(times)} calls")


if __name__ == "__main__":
    main()
