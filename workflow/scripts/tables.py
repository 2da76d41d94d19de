"""Summary table of the particle-laden runs (one row per case) and the trend table that states
each finding of the seed's Results with this run's numbers, from the netCDF files only."""
import sys

import numpy as np
import pandas as pd

import ncread

UNDISTURBED_PEAK = 20.0  # F_n* from the wall shear rate of the undisturbed channel (seed, Results)


def case_row(path):
    with ncread.open_case(path) as ds:
        agg, phi, h = ncread.point_of(ds)
        row = dict(case=ncread.name_of(path), agglomerate=agg, phi=phi, h_over_H=h,
                   n_agglomerates=int(ds.attrs.get("n_agglomerates", ds.sizes.get("agglomerate", 0))),
                   phi_achieved=float(ds.attrs.get("phi_achieved", np.nan)),
                   contacts=int(ds.sizes.get("contact", 0)), stats_steps=int(ds.attrs.get("stats_steps", 0)))
        count, mean, std, fmin, fmax = ncread.pooled_moments(ds)
        centres, edges, counts = ncread.histogram(ds)
        p01, p10, p50, p90, p99 = ncread.percentiles(edges, counts, [1, 10, 50, 90, 99])
        _, dens = ncread.pdf(ds)
        row.update(samples=count, Fn_mean=mean, Fn_std=std, Fn_p01=p01, Fn_p50=p50, Fn_p99=p99,
                   Fn_min=fmin, Fn_max=fmax)
        for side, start, label in (("high", p90, "tensile"), ("low", p10, "compressive")):
            better, coef, rms_g, rms_e = ncread.tail_fit(centres, dens, start, side, mean)
            row[f"{label}_tail"] = better
            row[f"{label}_tail_scale"] = coef
            row[f"{label}_tail_rms_gauss"] = rms_g
            row[f"{label}_tail_rms_exp"] = rms_e
        start, length = ncread.window(ds)
        n_agg = max(row["n_agglomerates"], 1)
        coll = float(ds["collisions_stats"]) if "collisions_stats" in ds else np.nan
        row.update(collisions_stats=coll, collisions_per_agglomerate_per_shear_time=coll / n_agg / length if length > 0 else np.nan,
                   stats_t_star=length, wall_time_s=float(ds.attrs.get("wall_time_s", np.nan)),
                   mlups=float(ds.attrs.get("mlups", np.nan)), status=str(ds.attrs.get("status", "")))
    return row


def summary(paths):
    return pd.DataFrame([case_row(p) for p in paths])


def _verdict(hits, total):
    if total == 0:
        return "not tested (no such cases)"
    return "yes" if hits == total else ("no" if hits == 0 else "partly")


def _width(row):
    return row.Fn_p99 - row.Fn_p01


def trend_tails_widen_with_phi(df):
    hits, total, notes = 0, 0, []
    for (agg, h), g in df.groupby(["agglomerate", "h_over_H"], sort=False):
        g = g.sort_values("phi")
        if len(g) < 2:
            continue
        w = [_width(r) for r in g.itertuples()]
        ok = all(b > a for a, b in zip(w, w[1:]))
        total += 1
        hits += ok
        notes.append(f"{agg} h/H={h:g}: " + " < ".join(f"{x:.3g}" for x in w) + ("" if ok else " (not monotone)"))
    return ("PDF tails widen with phi (1%-99% width increases with phi at fixed shape and geometry)",
            _verdict(hits, total), f"{hits}/{total} groups; " + "; ".join(notes))


def trend_doublets_narrower(df):
    hits, total, notes = 0, 0, []
    uni = df[df.h_over_H == 0]
    for phi, g in uni.groupby("phi"):
        w = {r.agglomerate: _width(r) for r in g.itertuples()}
        others = [w[k] for k in ("triplet", "quadruplet") if k in w]
        if "doublet" not in w or not others:
            continue
        ok = w["doublet"] < min(others)
        total += 1
        hits += ok
        notes.append(f"phi={phi:g}: " + ", ".join(f"{k} {v:.3g}" for k, v in w.items()))
    return ("doublets have narrower PDFs than triplets and quadruplets in the uniform channel",
            _verdict(hits, total), f"{hits}/{total} phi values; " + "; ".join(notes))


def trend_contractions_widen(df):
    hits, total, notes = 0, 0, []
    for (agg, phi), g in df.groupby(["agglomerate", "phi"], sort=False):
        base = g[g.h_over_H == 0]
        if base.empty:
            continue
        w0 = _width(base.iloc[0])
        for r in g[g.h_over_H > 0].itertuples():
            ok = _width(r) > w0
            total += 1
            hits += ok
            notes.append(f"{agg} phi={phi:g} h/H={r.h_over_H:g}: {w0:.3g} -> {_width(r):.3g}")
    return ("contractions widen the PDFs (1%-99% width at h/H > 0 above the uniform channel's)",
            _verdict(hits, total), f"{hits}/{total} pairs; " + "; ".join(notes))


def trend_gauss_to_exponential(df):
    hits, total, notes = 0, 0, []
    for (agg, phi), g in df[df.agglomerate.isin(["triplet", "quadruplet"])].groupby(["agglomerate", "phi"], sort=False):
        base, most = g[g.h_over_H == 0], g[g.h_over_H == g.h_over_H.max()]
        if base.empty or g.h_over_H.max() <= 0:
            continue
        b, m = base.iloc[0], most.iloc[0]
        for side in ("tensile", "compressive"):
            ok = b[f"{side}_tail"] == "gaussian" and m[f"{side}_tail"] == "exponential"
            total += 1
            hits += ok
            notes.append(f"{agg} phi={phi:g} {side}: h/H=0 {b[f'{side}_tail']}, h/H={m.h_over_H:g} {m[f'{side}_tail']}")
    return ("contractions turn the tails of triplets and quadruplets from Gaussian toward exponential",
            _verdict(hits, total), f"{hits}/{total} tails; " + "; ".join(notes))


def trend_peak_level(df):
    peaks = np.maximum(df.Fn_max.abs(), df.Fn_min.abs())
    if peaks.empty or not np.isfinite(peaks).any():
        return ("peak |F_n*| of order 50 (against ~20 from the undisturbed wall shear)", "not tested (no such cases)", "")
    top, med = float(np.nanmax(peaks)), float(np.nanmedian(peaks))
    verdict = "yes" if 25 <= med <= 100 else ("partly" if 25 <= top <= 200 else "no")
    return ("peak |F_n*| of order 50 (against ~20 from the undisturbed wall shear)", verdict,
            f"median over cases of max|F_n*| {med:.3g}, largest {top:.3g} ({top / UNDISTURBED_PEAK:.2g} x 20)")


TRENDS = (trend_tails_widen_with_phi, trend_doublets_narrower, trend_contractions_widen,
          trend_gauss_to_exponential, trend_peak_level)


def trends(df):
    rows = [dict(zip(("finding", "reproduced", "numbers"), f(df))) for f in TRENDS]
    return pd.DataFrame(rows)


def write(df, csv, md, title):
    df.to_csv(csv, index=False, float_format="%.6g")
    with open(md, "w") as fh:
        fh.write(f"# {title}\n\n" + ncread.markdown(df))


def main(inputs, out):
    df = summary(inputs)
    write(df, out["summary_csv"], out["summary_md"], "Normal contact force F_n* per case")
    write(trends(df), out["trends_csv"], out["trends_md"], "Findings of the seed against this run")


if "snakemake" in globals():
    sys.stderr = open(snakemake.log[0], "w")
    main(list(snakemake.input), dict(snakemake.output.items()))
