"""Sensitivity of the breakage study to the free parameters of the contact model (issue 29).

Two cases of the breakage study (``config/breakage.yaml``: its profile, seed and windows) are run
with each contact parameter the seed leaves free varied by a factor of two either way (the
soft-sphere stiffness ``stiffness_factor``, its switch-on distances ``delta0_over_a`` and
``delta0_wall_over_a`` together) and with the lubrication's saturation gap ``delta_over_a`` ten
times smaller and larger. Per run: the parents whose first bond failed in the window, the
breakage rate per parent per 1/gamma_w with its exact Poisson (Garwood) interval, the bond
failures, the largest overlap and the peak Mach number; per variant against the base run of its
case, the rate ratio and the two-sided p-value of the conditional binomial test of equal rates
(given k1 + k2 failures, k1 ~ Binomial(k1 + k2, E1 / (E1 + E2)) under equal rates).

    python scripts/breakage_sensitivity.py run --out /work/sensitivity      # 14 runs, two at a time (resumable)
    python scripts/breakage_sensitivity.py report --out /work/sensitivity   # docs/data/breakage-sensitivity.csv
    snakemake --cores 2 breakage --forcerun breakage                        # docs/breakage.md with its table

``run`` starts the missing runs two at a time (one thread each) through the CLI with
``--resume``; a stopped call resumes every unfinished run from its checkpoint.
"""
import argparse
import concurrent.futures as cf
import copy
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import xarray as xr
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
import breakage_study  # noqa: E402  (the measured rate, as the study computes it)
import survival  # noqa: E402  (the window cut and the two-rate test of the study)

#: (case name, point, tensile strength): the cases of the breakage study varied here
CASES = [("quadruplet_t10", ("quadruplet", 0.062, 0.0), 10.0), ("doublet_t6.31", ("doublet", 0.062, 0.0), 6.31)]
#: variant -> interactions keys (the base: the schema's defaults)
BASE_INTERACTIONS = {"stiffness_factor": 0.75, "delta0_over_a": 0.015, "delta0_wall_over_a": 0.0075,
                     "delta_over_a": 2.0e-4}
VARIANTS = {
    "base": {},
    "stiffness x0.5": {"stiffness_factor": 0.375},
    "stiffness x2": {"stiffness_factor": 1.5},
    "delta0 x0.5": {"delta0_over_a": 0.0075, "delta0_wall_over_a": 0.00375},
    "delta0 x2": {"delta0_over_a": 0.03, "delta0_wall_over_a": 0.015},
    "lubrication delta x0.1": {"delta_over_a": 2.0e-5},
    "lubrication delta x10": {"delta_over_a": 2.0e-3},
}


def _slug(name):
    return name.replace(" ", "_").replace(".", "p")


def cases():
    """{run name: case dict} of every case and variant."""
    with open(os.path.join(ROOT, "config", "breakage.yaml")) as fh:
        brk = yaml.safe_load(fh)
    out = {}
    for cname, (agg, phi, h), strength in CASES:
        for vname, keys in VARIANTS.items():
            case = copy.deepcopy(brk["profile"])
            case.update(agglomerate=agg, phi=phi, h_over_H=h, bonds={brk["mode"]: strength})
            case.setdefault("interactions", {}).update(keys)
            out[f"{cname}__{_slug(vname)}"] = case
    return out


def _run_one(out_dir, name, case):
    path = os.path.join(out_dir, f"{name}.yaml")
    with open(path, "w") as fh:
        yaml.safe_dump(case, fh)
    nc = os.path.join(out_dir, f"{name}.nc")
    if os.path.exists(nc) and not os.path.exists(f"{nc}.ckpt.npz"):
        return name, 0
    r = subprocess.run([sys.executable, "-m", "solver", "run", path, "--out", nc, "--threads", "1", "--resume"],
                       cwd=out_dir, capture_output=True, text=True)
    return name, r.returncode


def run(out_dir, jobs=2):
    os.makedirs(out_dir, exist_ok=True)
    with cf.ThreadPoolExecutor(jobs) as ex:
        for name, rc in ex.map(lambda kv: _run_one(out_dir, *kv), cases().items()):
            print(f"{name}: {'done' if rc == 0 else f'exit {rc}'}", flush=True)


def measure(path):
    """The breakage study's measured rate of one run, its failures, overlap and Mach number."""
    with xr.open_dataset(path) as ds:
        ds = ds.load()
    n = breakage_study.n_parents(ds)
    start = float(ds.attrs["spinup_end_t_star"])
    length = float(ds.attrs["stats_t_star"])
    first = breakage_study.parent_failure_times(ds["bond_failure_t_star"].values, ds["contact_agglomerate"].values, n)
    k, exposure, iv = breakage_study.first_event_rate(*survival.cut(first, start, length))
    return dict(parents=n, failed_parents=k, exposure=exposure, rate=iv.value, rate_lo=iv.lo, rate_hi=iv.hi,
                bond_failures=int(np.isfinite(ds["bond_failure_t_star"].values).sum()),
                max_overlap_over_a=float(ds["max_overlap_over_a"].max()), peak_mach=float(ds["mach_max"].max()),
                status=ds.attrs["status"], wall_time_s=float(ds.attrs["wall_time_s"]), code_commit=ds.attrs.get("code_commit", ""))


def report(out_dir, csv):
    rows = []
    for cname, _, strength in CASES:
        base = measure(os.path.join(out_dir, f"{cname}__base.nc"))
        for vname in VARIANTS:
            m = measure(os.path.join(out_dir, f"{cname}__{_slug(vname)}.nc"))
            c = survival.rate_test(m["failed_parents"], m["exposure"], base["failed_parents"], base["exposure"])
            rows.append(dict(case=cname, strength=strength, variant=vname, **m, ratio_to_base=c[0], ratio_lo=c[1],
                             ratio_hi=c[2], p_equal_rate=c[3]))
    df = pd.DataFrame(rows)
    os.makedirs(os.path.dirname(csv) or ".", exist_ok=True)
    df.to_csv(csv, index=False)
    print(df[["case", "variant", "failed_parents", "rate", "rate_lo", "rate_hi", "p_equal_rate", "max_overlap_over_a"]])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("what", choices=("run", "report"))
    ap.add_argument("--out", required=True, help="directory of the runs")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--csv", default=os.path.join(ROOT, "docs", "data", "breakage-sensitivity.csv"))
    a = ap.parse_args(argv)
    if a.what == "run":
        run(a.out, a.jobs)
    else:
        report(a.out, a.csv)


if __name__ == "__main__":
    main()
