"""The resolution check (target ``resolution``): the seed's findings judged at each sphere radius of
``config/resolution.yaml`` and compared between radii. Reads the netCDF files only; the
statistics, their intervals and the verdicts come from the summary and trend code of
``tables.py`` (``solver/stats/contact_statistics.py``, ``solver/stats/uncertainty.py``). Writes ``docs/resolution.md``,
its CSV (every case: statistics with intervals; every comparison: verdict per radius) and two
figures (the PDFs at every radius overlaid per point; statistics against a)."""
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import ncread  # noqa: E402
import tables  # noqa: E402

#: statistics shown per case (name of solver.stats.contact_statistics.STAT_NAMES) and in the figure against a
SHOWN = ("mean", "std", "width_1_99", "p0_1", "p99_9", "P_gt20", "P_lt20", "tail_shape_tensile",
         "tail_shape_compressive", "collision_rate")
PLOTTED = ("std", "width_1_99", "p99_9", "p0_1", "P_gt20", "P_lt20")


def radius_of(path):
    with ncread.open_case(path) as ds:
        return float(ds.attrs.get("a", np.nan))


def summary(paths):
    """The summary rows of every point at every radius (the runs of one point and radius are its
    replicas; the radius and the steps per 1/gamma_w scale together, the ``resolution`` block is
    an axis here) with its radius ``a`` and point label."""
    df = tables.summary(paths, axes=tables.POINT_AXES + ("resolution",))
    if len(df):
        df.insert(1, "a", [float(c["resolution"]["a"]) if "resolution" in c else radius_of(p)
                           for c, p in zip(df._case, df._path)])
        df.insert(2, "point", [f"{r.agglomerate} phi={r.phi:g} h/H={r.h_over_H:g}" for r in df.itertuples()])
    return df


def verdicts_by_radius(df):
    """Every comparison of the trend table made within each radius, side by side: one row per
    (finding, measure, comparison) with the difference [interval] and the verdict at each a, and
    whether the verdict at the smallest radius differs from the one at the largest."""
    radii = sorted(df.a.unique())
    per = {a: tables.trend_details(df[df.a == a].drop(columns=["a", "point"]).assign(
        _case=lambda d: [{k: v for k, v in c.items() if k != "resolution"} for c in d._case])) for a in radii}
    keys = ["finding", "measure", "kind", "comparison"]
    out = None
    for a in radii:
        d = per[a][keys + ["difference", "lo", "hi", "verdict"]].rename(
            columns={c: f"{c}_a{a:g}" for c in ("difference", "lo", "hi", "verdict")})
        out = d if out is None else out.merge(d, on=keys, how="outer")
    if out is None or out.empty:
        return pd.DataFrame(columns=keys + ["changes"])
    lo, hi = radii[0], radii[-1]
    out["changes"] = out[f"verdict_a{lo:g}"] != out[f"verdict_a{hi:g}"]
    return out


def relative_error(df):
    """Per point and statistic: the value at the smallest radius relative to the largest, with the
    interval of the difference (``uncertainty.difference``) over the largest's value."""
    from solver.stats import uncertainty

    radii = sorted(df.a.unique())
    lo, hi = radii[0], radii[-1]
    rows = []
    for point, g in df.groupby("point", sort=False):
        small, big = g[g.a == lo], g[g.a == hi]
        if small.empty or big.empty:
            continue
        s, b = small.iloc[0], big.iloc[0]
        for name in SHOWN:
            ref = b[tables.column(name)]
            d = uncertainty.difference(tables.interval_of(s, name), tables.interval_of(b, name))
            scale = abs(ref) if ref else np.nan
            rows.append(dict(point=point, statistic=name, value_small=s[tables.column(name)], value_large=ref,
                             relative=d.value / scale, relative_lo=d.lo / scale, relative_hi=d.hi / scale,
                             resolved=bool(d.lo > 0 or d.hi < 0)))
    return pd.DataFrame(rows)


def figure_pdfs(df, paths, stem):
    points = list(dict.fromkeys(df.point))
    fig, axes = plt.subplots(1, max(len(points), 1), figsize=(3.6 * max(len(points), 1), 3.0), squeeze=False,
                             sharey=True)
    by_case = dict(zip(df.case, zip(df.point, df.a)))
    for ax, point in zip(axes[0], points):
        for path in paths:
            name = ncread.name_of(path)
            if by_case.get(name, (None,))[0] != point:
                continue
            with ncread.open_case(path) as ds:
                x, dens = ncread.pdf(ds)
            keep = dens > 0
            ax.semilogy(x[keep], dens[keep], lw=0.9, label=f"a = {by_case[name][1]:g}")
        ax.set_title(point, fontsize=8)
        ax.set_xlabel(r"$F_n^*$")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("PDF")
    _save(fig, stem)


def figure_statistics(df, stem):
    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(2.9 * len(PLOTTED), 2.8), squeeze=False)
    for ax, name in zip(axes[0], PLOTTED):
        c = tables.column(name)
        for point, g in df.groupby("point", sort=False):
            g = g.sort_values("a")
            err = np.array([g[c] - g[f"{c}_lo"], g[f"{c}_hi"] - g[c]])
            ax.errorbar(g.a, g[c], yerr=np.where(np.isfinite(err), err, 0.0), marker="o", ms=3, capsize=2, label=point)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("a (lattice units)")
    axes[0, 0].legend(fontsize=6)
    _save(fig, stem)


def _save(fig, stem):
    fig.tight_layout()
    fig.savefig(stem, dpi=130)
    plt.close(fig)


def markdown(df, det, rel, config, figures):
    radii = sorted(df.a.unique())
    lo, hi = radii[0], radii[-1]
    lines = ["# The seed's findings at three sphere radii", "",
             "Generated by `snakemake --cores 2 resolution` (`workflow/scripts/resolution.py`) from "
             "`config/resolution.yaml`; do not edit by hand. Every run has the same profile and durations in "
             f"shear times; steps per 1/gamma_w scale with a from {config['steps_per_shear_time_at_a3']:g} at a = 3 "
             "(the same Mach number at every radius). Values [95 % interval across the replicas of a point at one "
             "radius] as in the summary table (`docs/results-default.md`); one replica: no interval, and the "
             "comparisons are untestable.", ""]
    cols = ["case", "a", "replicas", "stats_t_star", "tau_int", "n_batches", "stationary"]
    show = df[cols].copy()
    for name in SHOWN:
        show[tables.column(name)] = tables._with_interval(df, name)
    show["wall_time_s"] = df.wall_time_s.round(0)
    lines += ["## Every run", "", ncread.markdown(show), ""]
    changed = det[det.changes] if len(det) else det
    lines += [f"## Verdicts at a = {lo:g} and a = {hi:g}", "",
              f"{len(det)} comparisons of the trend table made within each radius; "
              f"{int(det.changes.sum()) if len(det) else 0} change verdict between a = {lo:g} and a = {hi:g}.", ""]
    keep = [c for c in det.columns if c.startswith(("finding", "measure", "comparison", "verdict_", "changes"))]
    lines += [ncread.markdown(det[keep]) if len(det) else "(no comparisons)", ""]
    for finding, g in det.groupby("finding", sort=False) if len(det) else []:
        n = int(g.changes.sum())
        lines.append(f"- **{finding}**: {'the verdict changes in ' + str(n) + ' of ' + str(len(g)) + ' comparisons' if n else 'no verdict changes'} "
                     f"between a = {lo:g} and a = {hi:g}.")
    lines += ["", f"## The default radius against the finest: (value at a = {lo:g} - value at a = {hi:g}) / value at a = {hi:g}", "",
              ncread.markdown(rel) if len(rel) else "(no pairs)", "",
              f"`resolved`: the interval of the difference excludes zero. {int(rel.resolved.sum()) if len(rel) else 0} of "
              f"{len(rel)} statistics differ beyond their sampling error.", ""]
    if len(changed):
        cost = df.groupby("a").wall_time_s.median()
        lines += [f"Since verdicts change, the findings above are to be read at a = {hi:g}; a case there cost "
                  f"{cost.get(hi, np.nan):.0f} s of wall time (median) against {cost.get(lo, np.nan):.0f} s at a = {lo:g}.", ""]
    lines += ["## Figures", ""] + [f"![{t}]({os.path.relpath(p, 'docs')})" for t, p in figures] + [""]
    return "\n".join(lines)


def main(inputs, out, config):
    df = summary(inputs)
    det = verdicts_by_radius(df) if len(df) else pd.DataFrame(columns=["changes"])
    rel = relative_error(df) if len(df) else pd.DataFrame()
    os.makedirs(os.path.dirname(out["pdfs"]), exist_ok=True)
    figure_pdfs(df, inputs, out["pdfs"])
    figure_statistics(df, out["statistics"])
    tables.public(df).to_csv(out["csv"], index=False, float_format="%.6g")
    det.to_csv(out["verdicts_csv"], index=False, float_format="%.6g")
    with open(out["doc"], "w") as fh:
        fh.write(markdown(df, det, rel, config, [("PDFs at every radius", out["pdfs"]),
                                                 ("statistics against a", out["statistics"])]))


smk = globals().get("snakemake")  # set when Snakemake runs this as a script
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main(list(smk.input), dict(smk.output.items()), smk.params.config)
