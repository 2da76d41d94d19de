"""Time of the flow diagnostics of a sample (``solver.lbm.diagnostics.summary``: mass, bulk
velocity, peak speed and Mach number) on the seed's channel at radius a: the one-pass kernel for
the uniform body force against the node-by-node path (the moments gathered at every fluid node,
which is what ``summary`` does when it is given a force field).

    python scripts/bench_diagnostics.py --a 3 --threads 1
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--a", type=float, default=3.0)
    ap.add_argument("--steps-per-shear-time", type=float, default=None,
                    help="default: 500 at a = 3, 1320 otherwise (the profiles)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--calls", type=int, default=10)
    args = ap.parse_args(argv)

    import numba
    import numpy as np

    from solver.case import units
    from solver.lbm import collision, diagnostics, fluid, geometry

    numba.set_num_threads(args.threads)
    spst = args.steps_per_shear_time or (500 if args.a == 3 else 1320)
    u = units.channel_units(channel=units.Channel(h_over_H=0.2), resolution=units.Resolution(a=args.a, steps_per_shear_time=spst))
    fl = fluid.Fluid(geometry.channel(u), collision.rates(u.nu), (u.f0, 0, 0), np.float32)
    fl.run(3)
    F = np.broadcast_to(fl.body_force[:, None], (3, fl.fluid_nodes.size))
    for name, fn in (("one pass", lambda: diagnostics.summary(fl)),
                     ("node by node", lambda: diagnostics.summary(fl, F))):
        fn()
        ts = []
        for _ in range(args.calls):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        print(f"a = {args.a:g}, {args.threads} thread(s), {name}: min {1e3 * min(ts):.1f} ms, "
              f"median {1e3 * float(np.median(ts)):.1f} ms")


if __name__ == "__main__":
    main()
