"""Summary table of the particle-laden runs (one row per case) and the trend table that states
each finding of the seed's Results with this run's numbers, from the netCDF files only."""
import sys

import numpy as np
import pandas as pd

import ncread

UNDISTURBED_PEAK = 20.0  # F_n* from the wall shear rate of the undisturbed channel (seed, Results)


def case_row(path):
    with ncread.open_case(path) as ds:
        if "Fn_star_counts" not in ds:  # single-phase: no contacts
            return None
        agg, phi, h = ncread.point_of(ds)
        row = dict(case=ncread.name_of(path), agglomerate=agg, phi=phi, h_over_H=h,
                   n_agglomerates=int(ds.attrs.get("n_agglomerates", ds.sizes.get("agglomerate", 0))),
                   phi_achieved=float(ds.attrs.get("phi_achieved", np.nan)),
                   contacts=int(ds.sizes.get("contact", 0)), stats_steps=int(ds.attrs.get("stats_steps", 0)))
        count, mean, std, fmin, fmax = ncread.pooled_moments(ds)
        centres, edges, counts = ncread.histogram(ds)
        # within-bin interpolation may overshoot the true extremes: clip to them
        p01, p10, p50, p90, p99 = np.clip(ncread.percentiles(edges, counts, [1, 10, 50, 90, 99]), fmin, fmax)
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
    return pd.DataFrame([r for r in map(case_row, paths) if r is not None])


def _verdict(hits, total):
    if total == 0:
        return "not tested (no such cases)"
    return "yes" if hits == total else ("no" if hits == 0 else "partly")


def _width(row):
    return row.Fn_p99 - row.Fn_p01


def _tally(finding, unit, checks):
    """(finding, verdict, numbers) from (holds, note) pairs, one per comparison."""
    checks = list(checks)
    hits = sum(bool(ok) for ok, _ in checks)
    return finding, _verdict(hits, len(checks)), f"{hits}/{len(checks)} {unit}; " + "; ".join(n for _, n in checks)


def _phi_checks(df):
    for (agg, h), g in df.groupby(["agglomerate", "h_over_H"], sort=False):
        w = [_width(r) for r in g.sort_values("phi").itertuples()]
        if len(w) >= 2:
            ok = all(y > x for x, y in zip(w, w[1:]))
            yield ok, f"{agg} h/H={h:g}: " + " -> ".join(f"{x:.3g}" for x in w) + ("" if ok else " (not monotone)")


def trend_tails_widen_with_phi(df):
    return _tally("PDF tails widen with phi (1%-99% width, phi ascending, increases at fixed shape and geometry)",
                  "groups", _phi_checks(df))


def _shape_checks(df):
    for phi, g in df[df.h_over_H == 0].groupby("phi"):
        w = {r.agglomerate: _width(r) for r in g.itertuples()}
        others = [w[k] for k in ("triplet", "quadruplet") if k in w]
        if "doublet" in w and others:
            yield w["doublet"] < min(others), f"phi={phi:g}: " + ", ".join(f"{k} {v:.3g}" for k, v in w.items())


def trend_doublets_narrower(df):
    return _tally("doublets have narrower PDFs than triplets and quadruplets in the uniform channel",
                  "phi values", _shape_checks(df))


def _contraction_pairs(df, shapes=None):
    """(shape, phi, uniform row, contracted rows) per shape and phi with a uniform-channel case."""
    sub = df if shapes is None else df[df.agglomerate.isin(shapes)]
    for (agg, phi), g in sub.groupby(["agglomerate", "phi"], sort=False):
        base = g[g.h_over_H == 0]
        if not base.empty:
            yield agg, phi, base.iloc[0], g[g.h_over_H > 0].sort_values("h_over_H")


def _widen_checks(df):
    for agg, phi, b, cont in _contraction_pairs(df):
        for r in cont.itertuples():
            yield _width(r) > _width(b), f"{agg} phi={phi:g} h/H={r.h_over_H:g}: {_width(b):.3g} -> {_width(r):.3g}"


def trend_contractions_widen(df):
    return _tally("contractions widen the PDFs (1%-99% width at h/H > 0 above the uniform channel's)",
                  "pairs", _widen_checks(df))


def _tail_checks(df):
    for agg, phi, b, cont in _contraction_pairs(df, ("triplet", "quadruplet")):
        if cont.empty:
            continue
        m = cont.iloc[-1]  # the strongest contraction
        for side in ("tensile", "compressive"):
            ok = b[f"{side}_tail"] == "gaussian" and m[f"{side}_tail"] == "exponential"
            yield ok, f"{agg} phi={phi:g} {side}: h/H=0 {b[f'{side}_tail']}, h/H={m.h_over_H:g} {m[f'{side}_tail']}"


def trend_gauss_to_exponential(df):
    return _tally("contractions turn the tails of triplets and quadruplets from Gaussian toward exponential",
                  "tails", _tail_checks(df))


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


smk = globals().get("snakemake")  # set when Snakemake runs this as a script:
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main(list(smk.input), dict(smk.output.items()))
