"""A/B of two checkouts with ``scripts/bench_coupling.py``: each checkout runs the benchmark in its
own process (its own ``solver`` package and numba cache), in rounds that alternate which goes
first (A B, B A, A B, ...), so that the machine's drift falls on both; prints, per part of the
step, the median and range over the rounds of each checkout's median and of the per-round ratio
B / A, and writes them with every round's JSON.

    python scripts/bench_ab.py --a-dir /path/to/baseline --b-dir . --rounds 3 -- \\
        --phi 0.093 --kind quadruplet --a 6 --steps-per-shear-time 1320 --n-iter 1 --repeats 3 --threads 2

Everything after ``--`` goes to ``bench_coupling.py`` unchanged (each checkout runs its own copy of
it; run nothing else on the machine meanwhile). ``--a-args`` / ``--b-args`` add options to one side
only, so that one checkout can be compared with itself under another option::

    python scripts/bench_ab.py --a-dir . --b-dir . --b-args "--inner rigid" --rounds 3 -- --a 6 ...
"""
import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile

KEYS = ("fluid", "ibm", "rest", "coupled", "fluid_forced")


def run_one(checkout, bench_args, out):
    """Run ``bench_coupling.py`` of ``checkout`` (its ``solver`` on the path) and return its JSON."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(checkout))
    cmd = [sys.executable, os.path.join(checkout, "scripts", "bench_coupling.py"), *bench_args, "--json", out]
    subprocess.run(cmd, check=True, env=env, cwd=checkout, stdout=subprocess.DEVNULL)
    with open(out) as fh:
        return json.load(fh)


def summary(values):
    """(median, min, max) of a list."""
    return statistics.median(values), min(values), max(values)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if "--" in argv:
        k = argv.index("--")
        own, bench_args = argv[:k], argv[k + 1:]
    else:
        own, bench_args = argv, []
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a-dir", required=True, help="checkout A (the baseline)")
    ap.add_argument("--b-dir", required=True, help="checkout B (the change)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds; each runs A and B once (>= 1)")
    ap.add_argument("--a-args", default="", help="options for A's bench_coupling.py only (one string)")
    ap.add_argument("--b-args", default="", help="options for B's bench_coupling.py only (one string)")
    ap.add_argument("--json", default=None, help="write the summary and every round's results here")
    args = ap.parse_args(own)
    if args.rounds < 1:
        ap.error(f"--rounds {args.rounds} is outside the allowed range: >= 1")
    for d in (args.a_dir, args.b_dir):
        if not os.path.isfile(os.path.join(d, "scripts", "bench_coupling.py")):
            ap.error(f"{d!r} is not a checkout of this project (no scripts/bench_coupling.py)")
    tmp = tempfile.mkdtemp(prefix="bench_ab_")
    rounds = []
    for r in range(args.rounds):
        order = ("A", "B") if r % 2 == 0 else ("B", "A")
        res = {}
        for who in order:
            extra = shlex.split(args.a_args if who == "A" else args.b_args)
            res[who] = run_one(args.a_dir if who == "A" else args.b_dir, [*bench_args, *extra],
                               os.path.join(tmp, f"{who}{r}.json"))
        rounds.append(dict(order="".join(order), A=res["A"], B=res["B"]))
        line = "  ".join(f"{k} {res['A']['median_ms'][k]:.2f}/{res['B']['median_ms'][k]:.2f}" for k in KEYS)
        print(f"round {r + 1} ({''.join(order)}), A/B ms: {line}", flush=True)
    out = {}
    print(f"\nmedian (range) over {args.rounds} rounds, ms; ratio B / A per round")
    for k in KEYS:
        a = [x["A"]["median_ms"][k] for x in rounds]
        b = [x["B"]["median_ms"][k] for x in rounds]
        q = [y / x for x, y in zip(a, b)]
        out[k] = dict(A=summary(a), B=summary(b), ratio=summary(q))
        print(f"  {k:<13} A {out[k]['A'][0]:7.2f} ({out[k]['A'][1]:.2f}-{out[k]['A'][2]:.2f})   "
              f"B {out[k]['B'][0]:7.2f} ({out[k]['B'][1]:.2f}-{out[k]['B'][2]:.2f})   "
              f"B/A {out[k]['ratio'][0]:.3f} ({out[k]['ratio'][1]:.3f}-{out[k]['ratio'][2]:.3f})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(a_dir=os.path.abspath(args.a_dir), b_dir=os.path.abspath(args.b_dir),
                           bench_args=bench_args, a_args=args.a_args, b_args=args.b_args, summary=out, rounds=rounds), fh, indent=1)
    return out


if __name__ == "__main__":
    main()
