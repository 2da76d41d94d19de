"""Breakage outlook from the recorded first passages (no extra solver runs): per case and for
each recorded F_n* threshold inside the configured range, the fraction of agglomerates any of
whose contacts reached it in the statistics window, and the breakage rate per agglomerate per
1/gamma_w = first passages / total time at risk (an agglomerate is at risk from the window start
until its first passage, or the whole window if it never crossed)."""
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import ncread  # noqa: E402

MODES = ("tensile", "compressive")


def rates(first_passage, start, length):
    """(fraction crossed, rate) per threshold from first_passage(threshold, agglomerate) in t*."""
    fp = np.asarray(first_passage, dtype=float)
    crossed = np.isfinite(fp)
    n_agg = fp.shape[1]
    at_risk = np.where(crossed, np.clip(fp - start, 0.0, length), length).sum(axis=1)
    frac = crossed.sum(axis=1) / n_agg if n_agg else np.full(fp.shape[0], np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.where(at_risk > 0, crossed.sum(axis=1) / at_risk, np.nan)
    return frac, rate


def case_rows(path, ranges):
    rows = []
    with ncread.open_case(path) as ds:
        if "first_passage_tensile" not in ds:
            return rows
        agg, phi, h = ncread.point_of(ds)
        start, length = ncread.window(ds)
        thr = ds["threshold"].values.astype(float)
        for mode in MODES:
            lo, hi = ranges[mode]
            keep = (thr >= lo) & (thr <= hi)
            fp = ds[f"first_passage_{mode}"].transpose("threshold", "agglomerate").values
            frac, rate = rates(fp, start, length)
            for t, f, r in zip(thr[keep], frac[keep], rate[keep]):
                rows.append(dict(case=ncread.name_of(path), agglomerate=agg, phi=phi, h_over_H=h, mode=mode,
                                 threshold=float(t), fraction_crossed=float(f), rate_per_agglomerate=float(r)))
    return rows


def table(paths, ranges):
    cols = ["case", "agglomerate", "phi", "h_over_H", "mode", "threshold", "fraction_crossed", "rate_per_agglomerate"]
    rows = [r for p in paths for r in case_rows(p, ranges)]
    return pd.DataFrame(rows, columns=cols)


def figure(df, study, outs):
    shapes, geoms = study["agglomerate"], study["h_over_H"]
    fig, axes = plt.subplots(len(geoms), len(shapes), figsize=(3.2 * len(shapes), 2.6 * len(geoms)),
                             sharex=True, sharey=True, squeeze=False)
    colours = dict(zip(sorted(study["phi"], reverse=True), ("C0", "C3", "C2", "C1", "C4", "C5")))
    for i, h in enumerate(geoms):
        for j, shape in enumerate(shapes):
            ax = axes[i, j]
            sub = df[(df.agglomerate == shape) & np.isclose(df.h_over_H, h)]
            if sub.empty:
                ax.text(0.5, 0.5, "no cases", ha="center", va="center", transform=ax.transAxes)
            for (phi, mode), g in sub.groupby(["phi", "mode"]):
                g = g[g.rate_per_agglomerate > 0]
                if not g.empty:
                    ax.loglog(g.threshold, g.rate_per_agglomerate, ".-" if mode == "tensile" else ".--", ms=3,
                              color=colours.get(phi, "k"), label=f"phi={phi:g} {mode}")
            ax.set_title(f"{shape}, h/H={h:g}", fontsize=9)
            if not df.empty:
                ax.set_xlim(df.threshold.min(), df.threshold.max())
            if i == len(geoms) - 1:
                ax.set_xlabel(r"threshold $|F_n^*|$")
            if j == 0:
                ax.set_ylabel(r"rate per agglomerate per $1/\dot\gamma_w$")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=6)
    fig.tight_layout()
    for out in outs:
        fig.savefig(out, dpi=120)
    plt.close(fig)


def main(inputs, ranges, study, out):
    df = table(inputs, ranges)
    df.to_csv(out["csv"], index=False, float_format="%.6g")
    with open(out["md"], "w") as fh:
        fh.write("# Breakage outlook: first passages of |F_n*| thresholds\n\n" + ncread.markdown(df))
    figure(df, study, [out["pdf"], out["png"]])


smk = globals().get("snakemake")  # set when Snakemake runs this as a script:
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main(list(smk.input), smk.params.ranges, smk.params.study, dict(smk.output.items()))
