"""Cost of the coupled step for every shape and loading of the study, at given resolutions: runs
``scripts/bench_coupling.py`` once per (a, agglomerate, phi), each in its own process (so that its
peak resident memory is its own), and writes the table of medians and ratios to the fluid-only
step of the same run as CSV and as a markdown table.

    python scripts/cost_table.py --a 3 6 --threads 2 --csv docs/data/coupling-cost.csv \
        --md cost.md [--steps-per-shear-time 3:660] [--n-iter 1]

Each row is one bench run (``--repeats`` x ``--steps`` timed steps of each kind, after
``--warmup`` coupled steps); the ratios are taken within that run. Take the figures only while
nothing else runs on the machine.
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
COLUMNS = ("a", "agglomerate", "phi", "threads", "n_iter", "steps_per_shear_time", "grid", "spheres",
           "fluid_ms", "ibm_ms", "coupled_ms", "ibm_over_fluid", "coupled_over_fluid", "peak_rss_mb",
           "populations_mb", "rss_over_populations")


def run_one(a, kind, phi, args):
    """One bench run; returns its row of the table."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "bench.json")
        cmd = [sys.executable, os.path.join(HERE, "bench_coupling.py"), "--a", str(a), "--kind", kind,
               "--phi", str(phi), "--threads", str(args.threads), "--steps", str(args.steps),
               "--repeats", str(args.repeats), "--warmup", str(args.warmup), "--json", out]
        spst = args.spst.get(a)
        if spst:
            cmd += ["--steps-per-shear-time", str(spst)]
        if args.n_iter:
            cmd += ["--n-iter", str(args.n_iter)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL if args.quiet else None)
        with open(out) as fh:
            r = json.load(fh)
    med = r["median_ms"]
    return dict(a=a, agglomerate=kind, phi=phi, threads=args.threads, n_iter=r["n_iter"],
                steps_per_shear_time=spst or "case default", grid="x".join(map(str, r["grid"])),
                spheres=r["n_spheres"], fluid_ms=round(med["fluid"], 2), ibm_ms=round(med["ibm"], 2),
                coupled_ms=round(med["coupled"], 2), ibm_over_fluid=round(r["ratio_to_fluid"]["ibm"], 2),
                coupled_over_fluid=round(r["ratio_to_fluid"]["coupled"], 2), peak_rss_mb=round(r["peak_rss_mb"]),
                populations_mb=round(r["populations_mb"]),
                rss_over_populations=round(r["peak_rss_mb"] / r["populations_mb"], 2))


def markdown(rows):
    """The rows as a markdown table."""
    head = ("a", "agglomerate", "φ", "spheres", "fluid ms", "IBM ms", "coupled ms", "IBM / fluid",
            "coupled / fluid", "peak RSS MB", "RSS / populations")
    keys = ("a", "agglomerate", "phi", "spheres", "fluid_ms", "ibm_ms", "coupled_ms", "ibm_over_fluid",
            "coupled_over_fluid", "peak_rss_mb", "rss_over_populations")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--a", type=float, nargs="+", default=[3.0, 6.0])
    ap.add_argument("--kinds", nargs="+", default=["doublet", "triplet", "quadruplet"])
    ap.add_argument("--phis", type=float, nargs="+", default=[0.031, 0.062, 0.093])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--n-iter", type=int, default=None)
    ap.add_argument("--steps-per-shear-time", nargs="*", default=[], metavar="A:N",
                    help="time steps per 1/gamma_w at radius A (default: the case default)")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--md", default=None)
    ap.add_argument("--quiet", action="store_true", help="hide the output of the bench runs")
    args = ap.parse_args(argv)
    try:
        args.spst = {float(k): float(v) for k, v in (s.split(":") for s in args.steps_per_shear_time)}
    except ValueError:
        ap.error(f"--steps-per-shear-time: A:N pairs expected, got {args.steps_per_shear_time}")
    rows = []
    for a in args.a:
        for kind in args.kinds:
            for phi in args.phis:
                rows.append(run_one(a, kind, phi, args))
                r = rows[-1]
                print(f"a = {a:g} {kind} phi {phi}: coupled {r['coupled_ms']} ms = {r['coupled_over_fluid']} "
                      f"fluid steps, peak {r['peak_rss_mb']} MB", flush=True)
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=COLUMNS)
            w.writeheader()
            w.writerows(rows)
    md = markdown(rows)
    if args.md:
        with open(args.md, "w") as fh:
            fh.write(md)
    print(md)
    return rows


if __name__ == "__main__":
    main()
