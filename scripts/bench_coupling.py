"""Cost of the particle coupling per time step against the fluid-only step, on the paper's channel.

Builds the channel case through the project's own code path (``solver.case.schema.validate`` of a case
dict, ``solver.run.loop.CaseRun``: scene, packing, calibrated input radius, Fluid, IBM, Interactions,
Suspension), starts it from the developed single-phase flow, runs a few warm-up steps (JIT and
the warm start of the forcing), then, in each repeat, times

(a) ``fluid``: the fluid-only step ``fluid.step(None)`` on the same fluid,
(b) ``ibm``: the immersed-boundary part of ``Suspension.step`` (``IBM.forces_for`` + ``IBM.clear``),
(c) ``rest``: the rest of ``Suspension.step`` (rigid-body update, interactions, checks), of which
    ``interactions``: everything that runs in ``solver/particles/`` interactions (neighbour lists,
    lubrication, soft-sphere forces, wall gaps),
(d) ``coupled``: the whole ``Suspension.step``, of which ``fluid_forced``:
    ``fluid.step(node_force, slot_runs)`` (the fluid step with the IBM's node force read along
    its x-runs; ``prepare`` included),
and, apart, the particle update of a step with a contact within reach (the sub-stepped path,
``Suspension._substep``, timed with the state restored), with ``--ab N`` the forced fluid step
with the force read on the forced runs and at every node against the fluid-only step, in N
interleaved rounds,

per step, and prints the median over all timed steps and the median of the per-repeat medians,
with the ratios to the fluid-only step. The parts are timed by wrapping the methods of the
objects of this run (no change to the solver); the wrappers cost ~1 us each. To compare two
checkouts, run this script from each in turn, alternating which goes first
(``scripts/bench_ab.py``): an IBM of another checkout timed in this process beside this one's read
0.78 (a = 3) and 0.97 (a = 6) of an identical copy on 2026-12-24, so it is not done here.

    python scripts/bench_coupling.py --phi 0.093 --kind quadruplet --a 6 --steps 20 --threads 2 \
        --json bench.json
"""
import argparse
import json
import os
import platform
import resource
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


class Clock:
    """Accumulates wall time per key over the calls of wrapped methods (outermost call only)."""

    def __init__(self):
        self.acc = {}
        self.depth = 0

    def wrap(self, obj, name, key):
        fn = getattr(obj, name)

        def timed(*args, **kw):
            if self.depth:
                return fn(*args, **kw)
            self.depth += 1
            t = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                self.acc[key] = self.acc.get(key, 0.0) + time.perf_counter() - t
                self.depth -= 1

        setattr(obj, name, timed)

    def take(self):
        out, self.acc = self.acc, {}
        return out


def build(args):
    from solver.case import settings as settings_mod
    from solver.run import loop as run_mod

    res = {"a": args.a}
    if args.steps_per_shear_time:
        res["steps_per_shear_time"] = args.steps_per_shear_time
    elif args.mach:
        res["mach"] = args.mach
    raw = {"scene": "channel", "agglomerate": args.kind, "phi": args.phi, "resolution": res,
           "precision": args.precision, "initial_flow": "developed", "seed": args.seed}
    if getattr(args, "n_iter", None):
        raw["ibm"] = {"n_iter": args.n_iter}
    if getattr(args, "inner", None):
        raw.setdefault("ibm", {})["inner"] = args.inner
    if getattr(args, "backend", None):
        raw["backend"] = args.backend
    case = settings_mod.from_case(raw)
    out = os.path.join(tempfile.mkdtemp(prefix="bench_coupling_"), "bench.nc")
    cr = run_mod.CaseRun(case, out)
    cr.initialise()
    return cr


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phi", type=float, default=0.093)
    ap.add_argument("--kind", default="quadruplet", choices=["sphere", "doublet", "triplet", "quadruplet"])
    ap.add_argument("--a", type=float, default=6.0, help="sphere radius in lattice units (sets H = a / a_over_H)")
    ap.add_argument("--steps-per-shear-time", type=float, default=None,
                    help="time steps per 1/gamma_w (default: the case default, 1320, or set by --mach)")
    ap.add_argument("--mach", type=float, default=None, help="expected peak Mach number (sets the steps per 1/gamma_w)")
    ap.add_argument("--steps", type=int, default=20, help="timed steps of each kind per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=10, help="coupled steps before timing")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--precision", default="float32", choices=["float32", "float64"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--n-iter", type=int, default=None, help="multi-direct forcing passes (case default: 3)")
    ap.add_argument("--inner", default=None, choices=["lattice", "rigid"],
                    help="the fluid inside the spheres, ibm.inner (case default: lattice)")
    ap.add_argument("--ab", type=int, default=0, metavar="N",
                    help="also time N interleaved rounds of fluid-only / forced (slots) / forced (field on the runs) / "
                         "forced (field everywhere) steps")
    ap.add_argument("--split-share", type=float, default=None,
                    help="IBM.SPLIT_SHARE: clusters above this share of nsph / threads are forced by all threads "
                         "together (inf: every cluster on one thread; 0: every cluster by all threads)")
    ap.add_argument("--json", default=None, help="write the results to this file")
    args = ap.parse_args(argv)
    import numba
    import numpy as np

    numba.set_num_threads(args.threads)
    t0 = time.perf_counter()
    cr = build(args)
    t_build = time.perf_counter() - t0
    fl, sp = cr.fluid, cr.susp
    b, ib = sp.bodies, sp.ibm
    if args.split_share is not None:
        ib.SPLIT_SHARE = args.split_share
    geo = cr.geometry
    print(f"channel {geo.nx}x{geo.ny}x{geo.nz} {args.precision}, {b.n} {args.kind}s = {b.r.shape[0]} spheres, "
          f"{ib.n_markers} markers each, n_iter {ib.n_iter}, {args.threads} threads, "
          f"node force read along its runs (built in {t_build:.1f} s)")

    clock = Clock()
    clock.wrap(fl, "prepare", "fluid_forced")
    clock.wrap(fl, "step", "fluid_forced")
    clock.wrap(ib, "forces_for", "ibm")
    clock.wrap(ib, "forces", "ibm")
    clock.wrap(ib, "clear", "ibm")
    if sp.inter is not None:
        for name in ("update_neighbours", "build", "forces", "implicit_lubrication", "wall_gaps"):
            clock.wrap(sp.inter, name, "interactions")

    t0 = time.perf_counter()
    for _ in range(args.warmup):
        sp.step()
    for _ in range(2):
        fl.step(None)
    clock.take()
    t_warm = time.perf_counter() - t0
    print(f"warm-up ({args.warmup} coupled steps, JIT included): {t_warm:.1f} s")

    keys = ("fluid", "ibm", "rest", "interactions", "coupled", "fluid_forced")
    has_stages = hasattr(ib, "timing")
    if has_stages:
        ib.timing = {}
    coupled_steps = 0
    per_rep = {k: [] for k in keys}
    all_steps = {k: [] for k in keys}
    for rep in range(args.repeats):
        steps = {k: [] for k in keys}
        # fluid only (the suspension is frozen for these steps: a small perturbation that the
        # warm-started forcing removes within a step or two)
        for _ in range(args.steps):
            t = time.perf_counter()
            fl.step(None)
            steps["fluid"].append(time.perf_counter() - t)
        clock.take()
        for _ in range(args.steps):
            t = time.perf_counter()
            sp.step()
            dt = time.perf_counter() - t
            parts = clock.take()
            steps["coupled"].append(dt)
            steps["ibm"].append(parts.get("ibm", 0.0))
            steps["fluid_forced"].append(parts.get("fluid_forced", 0.0))
            steps["interactions"].append(parts.get("interactions", 0.0))
            steps["rest"].append(dt - parts.get("ibm", 0.0) - parts.get("fluid_forced", 0.0))
            coupled_steps += 1
        for k in keys:
            per_rep[k].append(statistics.median(steps[k]))
            all_steps[k] += steps[k]
        print(f"  repeat {rep + 1}: " + "  ".join(f"{k} {1e3 * per_rep[k][-1]:.2f}" for k in keys) + "  (ms)")

    # the particle update when a contact is within reach: the sub-stepped path of
    # Suspension.step (velocity Verlet with implicit lubrication; solver/run/suspension.py), timed on
    # its own with the state restored after each call
    sub = []
    if sp.inter is not None and not sp.fixed:
        state = [a.copy() for a in (b.x, b.v, b.q, b.L)]
        f_soft, f_lub = sp.f_soft.copy(), sp.f_lub.copy()
        for _ in range(5 * args.repeats):
            t = time.perf_counter()
            sp._substep(sp.n_sub_contact)
            sub.append(time.perf_counter() - t)
            for a, v in zip((b.x, b.v, b.q, b.L), state):
                a[:] = v
            b.update_spheres()
            sp.f_soft[:], sp.f_lub[:] = f_soft, f_lub
        clock.take()
    # the forced fluid step alone, force read on the IBM's forced runs or at every node, against
    # the fluid-only step, interleaved step by step (less exposed to the machine's drift than the
    # timings above); the force and runs are those of one more IBM call
    ab = {}
    if args.ab:
        fl.prepare()
        if sp.fixed:
            ib.forces(b.r, np.zeros_like(b.r), np.zeros_like(b.r))
        else:
            ib.forces_for(b)
        F, runs = ib.force.copy(), tuple(np.array(a) for a in ib.forced_runs)
        Fs, slot_runs = ib.node_force.copy(), tuple(np.array(a) for a in ib.slot_runs)
        ib.clear()
        step = type(fl).step  # not the wrapped or replaced instance attribute
        variants = {"fluid": (None,), "forced_slots": (Fs, slot_runs), "forced_runs": (F, runs), "forced_dense": (F,)}
        ts = {k: [] for k in variants}
        for _ in range(args.ab):
            for k, a in variants.items():
                for _ in range(2):  # both parities
                    t = time.perf_counter()
                    step(fl, *a)
                    ts[k].append(time.perf_counter() - t)
        clock.take()
        ab = {k: statistics.median(v) / statistics.median(ts["fluid"]) for k, v in ts.items()}
    clock.take()
    med = {k: statistics.median(all_steps[k]) for k in keys}
    med_rep = {k: statistics.median(per_rep[k]) for k in keys}
    f = med["fluid"]
    print(f"\nper step, median of {args.repeats} x {args.steps} steps (median of repeat medians), ms; ratio to fluid-only")
    for k in keys:
        print(f"  {k:<13} {1e3 * med[k]:8.2f}  ({1e3 * med_rep[k]:8.2f})   {med[k] / f:7.3f}")
    mlups = geo.fluid_count / f / 1e6
    print(f"  fluid-only: {mlups:.1f} MLUPS")
    sub_ms = 1e3 * statistics.median(sub) if sub else None
    if sub:
        print(f"  particle update with a contact in reach ({sp.n_sub_contact} sub-steps): {sub_ms:.2f} ms"
              f" = {sub_ms / (1e3 * f):.3f} of the fluid step")
    if ab:
        print(f"  interleaved ({args.ab} x 2 steps each): forced step / fluid-only step = "
              f"{ab['forced_slots']:.3f} (node force on the slots, read along the runs), {ab['forced_runs']:.3f} "
              f"(field read on the forced runs), {ab['forced_dense']:.3f} (field read at every node)")
    stages = {}
    if has_stages and ib.timing:
        stages = {k: 1e3 * v / coupled_steps for k, v in ib.timing.items()}
        print("  IBM stages (mean ms per step): " + "  ".join(f"{k} {v:.2f}" for k, v in stages.items()))
    res = dict(
        args=vars(args), machine=dict(node=platform.node(), processor=platform.processor(), cpus=os.cpu_count(),
                                      python=platform.python_version(), numba=numba.__version__),
        grid=[geo.nx, geo.ny, geo.nz], n_agglomerates=int(b.n), n_spheres=int(b.r.shape[0]),
        markers_per_sphere=int(ib.n_markers), n_iter=int(ib.n_iter), fluid_mlups=mlups,
        median_ms={k: 1e3 * v for k, v in med.items()}, median_of_repeats_ms={k: 1e3 * v for k, v in med_rep.items()},
        per_repeat_ms={k: [1e3 * v for v in per_rep[k]] for k in keys},
        ratio_to_fluid={k: med[k] / f for k in keys}, ibm_stages_mean_ms=stages,
        forced_step_interleaved_ratio=ab, substep_ms=sub_ms,
        n_sub_contact=int(getattr(sp, "n_sub_contact", 0)))
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    res["populations_mb"] = cr.fluid.f.nbytes / 1e6
    print(f"  peak resident memory {res['peak_rss_mb']:.0f} MB = {res['peak_rss_mb'] / res['populations_mb']:.2f} x "
          f"the populations ({res['populations_mb']:.0f} MB)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return res


if __name__ == "__main__":
    main()
