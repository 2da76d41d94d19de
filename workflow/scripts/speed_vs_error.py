"""The speed-against-error report (rule ``speed_vs_error``): the records of every
``python -m solver validate`` run into ``results/speed_vs_error/table.csv``, one figure per problem
of error against wall time (log-log, one line per knob) and ``docs/speed-vs-error.md`` with the
tables, the figures and what the study's profiles imply. Every number comes from the records.

Errors: the run's own (against the analytic or published reference), except ``ridge`` (against
the run with the largest a) and ``multiphase`` (the difference from the base run in units of the
base run's standard deviation of F_n*). A run's error in the figures is the largest |error| of
its quantities.
"""
import glob
import json
import os
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import yaml  # noqa: E402

KNOBS = ("a", "steps_per_shear_time", "precision", "n_iter", "prefactor", "seed")
TITLES = {
    "duct": "Square duct against the series",
    "ridge": "Channel with the ridge (h/H = 0.2) against the finest run",
    "sc_drag": "Held sphere in a simple-cubic array against Zick & Homsy / Sangani & Acrivos",
    "doublet_shear": "Free doublet in simple shear against creeping flow (period 7.80/gamma, peak 19.2)",
    "approach": "Two spheres approaching against the exact two-sphere law",
    "multiphase": "Quadruplets, phi = 0.062, uniform channel: F_n* statistics against the base run",
}


def load(paths):
    rows = []
    for p in paths:
        tag = os.path.basename(p)[:-5]
        with open(p) as fh:
            for r in json.load(fh):
                r["run"] = tag
                knob, _, value = tag.partition("-")
                r["knob"], r["value"] = ("base", "") if tag == "base" else (knob, value)
                rows.append(r)
    return pd.DataFrame(rows)


def relative_errors(df):
    """Fill in the errors taken against other runs (ridge: finest a; multiphase: the base)."""
    df = df.copy()
    rid = df["problem"] == "ridge"
    if rid.any():
        finest = df[rid].sort_values("knob_a").iloc[-1]
        df.loc[rid, "reference"] = finest["measured"]
        df.loc[rid, "error"] = df.loc[rid, "measured"] / finest["measured"] - 1.0
        df.loc[rid & (df["run"] == finest["run"]), "error"] = np.nan  # the reference itself
    mp = df["problem"] == "multiphase"
    if mp.any():
        base = df[mp & (df["run"] == "base")].set_index("quantity")["measured"]
        if "std" in base:
            for q in ("mean", "std", "p01", "p99"):
                sel = mp & (df["quantity"] == q)
                df.loc[sel, "reference"] = base.get(q, np.nan)
                df.loc[sel, "error"] = (df.loc[sel, "measured"] - base.get(q, np.nan)) / base["std"]
            df.loc[mp & (df["run"] == "base"), "error"] = np.nan
    return df


def per_run(df):
    """One row per run: wall time and the largest |error| of its quantities."""
    g = df.groupby(["problem", "run"])
    out = g.agg(knob=("knob", "first"), value=("value", "first"), wall_s=("wall_s", "first"),
                mlups=("mlups", "first"), peak_rss_mb=("peak_rss_mb", "first"))
    out["worst_error"] = g["error"].apply(lambda e: np.nanmax(np.abs(e.values)) if np.isfinite(e.values).any() else np.nan)
    return out.reset_index()


def figure(runs, problem, path):
    r = runs[runs["problem"] == problem]
    base = r[r["run"] == "base"]
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    for knob in sorted(set(r["knob"]) - {"base"}):
        k = pd.concat([base, r[r["knob"] == knob]]).sort_values("wall_s")
        k = k[np.isfinite(k["worst_error"]) & (k["worst_error"] > 0)]
        if k.empty:
            continue
        ax.plot(k["wall_s"], k["worst_error"], "o-", label=knob)
        for _, row in k.iterrows():
            ax.annotate(row["value"] or "base", (row["wall_s"], row["worst_error"]), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wall time of the run (s, one thread)")
    ax.set_ylabel("largest |relative error|")
    ax.set_title(TITLES.get(problem, problem), fontsize=8)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(x, pct=False):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    if pct:
        return f"{x:+.2e}" if 0 < abs(x) < 1e-3 else f"{100 * x:+.2f}%"
    return f"{x:.4g}"


def problem_table(df, problem):
    d = df[df["problem"] == problem]
    multiphase = problem == "multiphase"
    head = "| run | quantity | measured | reference | error" + (" (in std of the base)" if multiphase else "") + \
        " | wall s | MLUPS | peak MB |\n|---|---|---|---|---|---|---|---|\n"
    lines = []
    for _, r in d.iterrows():
        err = _fmt(r["error"]) if multiphase else _fmt(r["error"], pct=True)
        lines.append(f"| {r['run']} | {r['quantity']} | {_fmt(r['measured'])} | {_fmt(r['reference'])} | {err} | "
                     f"{r['wall_s']:.1f} | {_fmt(r['mlups'])} | {r['peak_rss_mb']:.0f} |")
    return head + "\n".join(lines) + "\n"


def _profile(path):
    with open(path) as fh:
        p = (yaml.safe_load(fh) or {}).get("profile", {})
    res = p.get("resolution", {})
    return dict(a=res.get("a"), steps_per_shear_time=res.get("steps_per_shear_time"),
                precision=p.get("precision", "float32"), n_iter=(p.get("ibm") or {}).get("n_iter", 3),
                prefactor=(p.get("interactions") or {}).get("prefactor", "classical"))


def _same(x, v):
    """Whether a table value (numbers come back as floats) equals a profile's value."""
    try:
        return float(x) == float(v)
    except (TypeError, ValueError):
        return str(x) == str(v)


def profile_section(df, profiles):
    """What each profile's settings imply: for every knob where it differs from a problem's base, the
    matching run's errors and its wall time against the base's."""
    out = ["## The study's profiles against these runs\n"]
    for name, path in profiles.items():
        if not os.path.exists(path):
            continue
        p = _profile(path)
        steps = p["steps_per_shear_time"]
        steps3 = None if steps is None or p["a"] is None else round(float(steps) * 3.0 / float(p["a"]))
        out.append(f"### {name} (`config/{os.path.basename(path)}`): a = {p['a']}, {steps} steps per 1/gamma_w "
                   f"({steps3} at a = 3), {p['precision']}, n_iter {p['n_iter']}, lubrication prefactor "
                   f"{p['prefactor']}\n")
        want = dict(a=p["a"], steps_per_shear_time=steps3, precision=p["precision"], n_iter=p["n_iter"],
                    prefactor=p["prefactor"])
        lines = []
        for problem in sorted(set(df["problem"])):
            d = df[df["problem"] == problem]
            base = d[d["run"] == "base"]
            if base.empty:
                continue
            b0 = base.iloc[0]
            for knob, value in want.items():
                col = f"knob_{knob}"
                if value is None or col not in d or _same(b0[col], value):
                    continue
                match = d[(d["knob"] == knob) & d[col].map(lambda x: _same(x, value))]
                if match.empty:
                    continue
                wall = float(match["wall_s"].iloc[0]) / float(b0["wall_s"])
                bmap = base.set_index("quantity")["error"]
                parts = []
                for q, e in zip(match["quantity"], match["error"]):
                    if not np.isfinite(e):
                        continue
                    if problem == "multiphase":
                        parts.append(f"{q}: {_fmt(e)} std")
                    else:
                        parts.append(f"{q}: {_fmt(e, pct=True)} (base {_fmt(bmap.get(q, np.nan), pct=True)})")
                errs = "; ".join(parts)
                lines.append(f"- {problem}, {knob} = {value}: wall time {wall:.2f} x the base's; {errs}")
        out.append("\n".join(lines) + "\n" if lines else "Every knob of this profile is at the problems' base.\n")
    return "\n".join(out)


def main(inputs, table, doc, figures, variant, profiles, table_copy=None):
    t0 = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    df = relative_errors(load(inputs))
    cols = ["problem", "run", "knob", "value", "quantity", "measured", "reference", "error", "wall_s", "mlups",
            "peak_rss_mb"] + [c for c in df.columns if c.startswith("knob_")]
    os.makedirs(os.path.dirname(table), exist_ok=True)
    df[cols].to_csv(table, index=False)
    if table_copy:
        os.makedirs(os.path.dirname(table_copy), exist_ok=True)
        df[cols].to_csv(table_copy, index=False)
    runs = per_run(df)
    for path in figures:
        figure(runs, os.path.basename(path)[:-4], path)
    total = runs["wall_s"].sum()
    parts = [f"# Speed against error\n\nGenerated by `snakemake --cores 2 speed_vs_error` (variant `{variant}`) "
             f"on {t0}: {len(runs)} runs, {total:.0f} s of run wall time in all (one thread each, two at a "
             f"time). Table: `results/speed_vs_error/table.csv` (copy: `docs/data/speed-vs-error.csv`); knobs and problems: "
             f"`config/speed_vs_error.yaml`, `solver/validation/runner.py`. Do not edit by hand.\n\n"
             f"Errors are relative to the problem's reference value; the ridge's to the run with the largest a; "
             f"the multiphase statistics' are differences from the base run in units of its standard deviation "
             f"of F_n* (the second seed of the base shows what a window this short can resolve). Wall "
             f"times include the start of the process (numba caches warm) and are taken while the other "
             f"job of the pair runs, which shares the memory bandwidth: compare them to the base within a "
             f"problem, and read small differences as noise.\n"]
    for problem in sorted(set(df["problem"])):
        fig = f"figures/speed-vs-error/{problem}.png"
        parts.append(f"## {TITLES.get(problem, problem)}\n\n{problem_table(df, problem)}\n![{problem}]({fig})\n")
    parts.append(profile_section(df, profiles))
    with open(doc, "w") as fh:
        fh.write("\n".join(parts))


if __name__ == "__main__" and "snakemake" not in globals():
    # python workflow/scripts/speed_vs_error.py RUNS_DIR OUT_DIR: rebuild the report from records
    runs_dir, out = sys.argv[1], sys.argv[2]
    paths = sorted(glob.glob(os.path.join(runs_dir, "*", "*.json")))
    problems = sorted({os.path.basename(os.path.dirname(p)) for p in paths})
    main(paths, os.path.join(out, "table.csv"), os.path.join(out, "speed-vs-error.md"),
         [os.path.join(out, "figures", "speed-vs-error", f"{p}.png") for p in problems], "local",
         {"default": "config/config.yaml", "paper": "config/paper.yaml"})
elif "snakemake" in globals():
    sm = globals()["snakemake"]
    sys.stderr = open(sm.log[0], "w")
    main(list(sm.input), sm.output.table, sm.output.doc, list(sm.output.figures), sm.params.variant,
         dict(sm.params.profiles), sm.output.table_copy)
