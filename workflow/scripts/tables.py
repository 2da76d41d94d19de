"""Summary table of the particle-laden runs (one row per case, every pooled statistic with its 95 %
batch-means interval) and the trend table that judges each finding of the seed's Results by
differences with intervals, from the netCDF files only. The estimators are in the solver package
(``solver/stats/contact_statistics.py``, ``solver/stats/uncertainty.py``); this script only reads and tabulates."""
import sys

import numpy as np
import pandas as pd

import ncread
from solver.stats import contact_statistics as statistics
from solver.stats import uncertainty

UNDISTURBED_PEAK = 20.0  # F_n* from the wall shear rate of the undisturbed channel (seed, Results)
#: summary column of each statistic of solver.stats.contact_statistics.STAT_NAMES
COLUMN = {"mean": "Fn_mean", "std": "Fn_std", "p0_1": "Fn_p0_1", "p1": "Fn_p01", "p99": "Fn_p99",
          "p99_9": "Fn_p99_9", "width_1_99": "Fn_width_1_99", "width_0_1_99_9": "Fn_width_0_1_99_9",
          "collision_rate": "collisions_per_agglomerate_per_shear_time"}
#: family-wise level of the stationarity check (Bonferroni over the statistics of one case)
DRIFT_LEVEL = 1.0 - (1.0 - uncertainty.LEVEL) / len(statistics.STAT_NAMES)


def column(name):
    return COLUMN.get(name, name)


def _intervals(ds, row, fmin, fmax):
    """The statistics of the run with their intervals, the batching and the stationarity check."""
    parts = ncread.block_parts(ds)
    tau, block, m, k = ncread.batching(ds)
    row.update(tau_int=tau, block=block, batch=m * block if parts is not None else np.nan, n_batches=k)
    n_agg = max(row["n_agglomerates"], 1)
    T = float(ds.attrs.get("steps_per_shear_time", np.nan))
    if parts is None:  # a file without time blocks: no intervals
        for name in statistics.STAT_NAMES:
            row.update({f"{column(name)}{x}": np.nan for x in ("_lo", "_hi", "_se")})
        row.update(interval_dof=np.nan, stationary="untested (no time blocks)")
        return
    edges = ds["Fn_star_bin_edges"].values.astype(float)
    est = statistics.estimates(edges, parts, m, n_agg, T)
    for name, iv in est.items():
        c = column(name)
        value = iv.value
        if name.startswith("p"):  # within-bin interpolation may overshoot the true extremes
            value = float(np.clip(value, fmin, fmax))
        if c not in row or name.startswith(("p", "width")):
            row[c] = value
        row.update({f"{c}_lo": iv.lo, f"{c}_hi": iv.hi, f"{c}_se": iv.se})
    row["interval_dof"] = est["mean"].dof
    row["stationary"] = _stationarity(edges, parts, m, n_agg, T)


def _stationarity(edges, parts, m, n_agg, T):
    """"yes" when the two halves of the window agree on every statistic within the interval of
    their difference (family-wise level DRIFT_LEVEL), else "drifting: <statistics>"."""
    if parts.shape[0] // 2 < 2 * m:
        return "untested (fewer than 2 batches per half)"
    d = statistics.drift(edges, parts, m, n_agg, T, level=DRIFT_LEVEL)
    bad = [k for k, iv in d.items() if np.isfinite(iv.lo) and (iv.lo > 0 or iv.hi < 0)]
    return "yes" if not bad else "drifting: " + ", ".join(bad)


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
                   stats_t_star=length)
        _intervals(ds, row, fmin, fmax)
        row.update(wall_time_s=float(ds.attrs.get("wall_time_s", np.nan)),
                   mlups=float(ds.attrs.get("mlups", np.nan)), status=str(ds.attrs.get("status", "")))
    return row


def summary(paths):
    return pd.DataFrame([r for r in map(case_row, paths) if r is not None])


# -- the trend table: each finding of the seed judged by differences with intervals -----------------
#: the seed's cases: all three phi in the uniform channel, phi = 0.031 and 0.062 in the contractions
SEED_PHI_CONTRACTED = (0.031, 0.062)
TAILS_BOTH = tuple(f"P_gt{x:g}" for x in statistics.TAIL_X) + tuple(f"P_lt{x:g}" for x in statistics.TAIL_X)
#: (finding, comparison generator, [(measure, kind, direction)])
WIDEN = [*((m, "tail", +1) for m in TAILS_BOTH), ("p99_9", "tail", +1), ("p0_1", "tail", -1),
         ("width_0_1_99_9", "tail", +1), ("std", "body", +1), ("width_1_99", "body", +1)]


def in_seed(row):
    return bool(row.h_over_H == 0 or any(np.isclose(row.phi, p) for p in SEED_PHI_CONTRACTED))


def interval_of(row, name):
    c = column(name)
    return uncertainty.Interval(row[c], row.get(f"{c}_se", np.nan), row.get("interval_dof", np.nan),
                                row.get(f"{c}_lo", np.nan), row.get(f"{c}_hi", np.nan))


def _phi_pairs(df):
    """Consecutive phi at fixed shape and geometry: (label, lower-phi row, higher-phi row, note)."""
    for (agg, h), g in df.groupby(["agglomerate", "h_over_H"], sort=False):
        rows = [r for _, r in g.sort_values("phi").iterrows()]
        for lo, hi in zip(rows, rows[1:]):
            yield f"{agg} h/H={h:g}: phi {lo.phi:g} -> {hi.phi:g}", lo, hi


def _shape_pairs(df):
    for phi, g in df[df.h_over_H == 0].groupby("phi"):
        rows = {r.agglomerate: r for _, r in g.iterrows()}
        for other in ("triplet", "quadruplet"):
            if "doublet" in rows and other in rows:
                yield f"phi={phi:g}: doublet -> {other}", rows["doublet"], rows[other]


def _contraction_pairs(df, shapes=None, strongest=False):
    sub = df if shapes is None else df[df.agglomerate.isin(shapes)]
    for (agg, phi), g in sub.groupby(["agglomerate", "phi"], sort=False):
        base = g[g.h_over_H == 0]
        cont = g[g.h_over_H > 0].sort_values("h_over_H")
        if base.empty or cont.empty:
            continue
        for _, r in (cont.iloc[-1:] if strongest else cont).iterrows():
            yield f"{agg} phi={phi:g}: h/H 0 -> {r.h_over_H:g}", base.iloc[0], r


def _seed_exception(label, measure):
    """The seed's one exception to 'tails higher at higher phi': doublets at h/H = 0.3, whose
    compressive forces are higher at phi = 0.031 than at 0.062 (Fig. 6, lower left)."""
    return label == "doublet h/H=0.3: phi 0.031 -> 0.062" and (measure.startswith("P_lt") or measure == "p0_1")


FINDINGS = (
    ("tails of the PDF lie higher at higher phi (both ends)", _phi_pairs, WIDEN),
    ("doublets have narrower PDFs than triplets and quadruplets (uniform channel)", _shape_pairs,
     [("width_0_1_99_9", "tail", +1), ("P_gt20", "tail", +1), ("P_lt20", "tail", +1),
      ("std", "body", +1), ("width_1_99", "body", +1)]),
    ("contractions widen the PDFs", _contraction_pairs, WIDEN),
    ("contractions turn the tails of triplets and quadruplets from Gaussian toward exponential",
     lambda df: _contraction_pairs(df, ("triplet", "quadruplet"), strongest=True),
     [("tail_shape_tensile", "shape", +1), ("tail_shape_compressive", "shape", +1)]),
)


def trend_details(df):
    """One row per finding, measure and comparison: the difference (second - first case) with its
    interval (solver.stats.uncertainty.difference) and the verdict (solver.stats.uncertainty.verdict) against
    the seed's direction; ``in_seed`` False where the comparison involves a case the seed did not
    run (phi = 0.093 in a contraction)."""
    rows = []
    for finding, pairs, measures in FINDINGS:
        for label, a, b in pairs(df):
            for measure, kind, direction in measures:
                if _seed_exception(label, measure):
                    direction, note = -direction, "seed: the exception (compressive higher at phi 0.031)"
                else:
                    note = ""
                d = uncertainty.difference(interval_of(b, measure), interval_of(a, measure))
                rows.append(dict(finding=finding, measure=measure, kind=kind, comparison=label,
                                 in_seed=in_seed(a) and in_seed(b), expected="+" if direction > 0 else "-",
                                 first=a[column(measure)], second=b[column(measure)], difference=d.value,
                                 lo=d.lo, hi=d.hi, verdict=uncertainty.verdict(d, direction), note=note))
    return pd.DataFrame(rows, columns=["finding", "measure", "kind", "comparison", "in_seed", "expected", "first",
                                       "second", "difference", "lo", "hi", "verdict", "note"])


def _counts(v):
    n = len(v)
    if n == 0:
        return "none"
    return f"{(v == 'yes').sum()} yes, {(v == 'no').sum()} no, {(v == 'unresolved').sum()} unresolved of {n}"


def _overall(v):
    if len(v) == 0:
        return "not tested (no such cases)"
    for word in ("yes", "no", "unresolved"):
        if (v == word).all():
            return word
    return "mixed"


def trend_peak_level(df):
    peaks = np.maximum(df.Fn_max.abs(), df.Fn_min.abs()) if len(df) else pd.Series(dtype=float)
    name = "peak |F_n*| of order 50 (against ~20 from the undisturbed wall shear)"
    if peaks.empty or not np.isfinite(peaks).any():
        return (name, "not tested (no such cases)", "")
    top, med = float(np.nanmax(peaks)), float(np.nanmedian(peaks))
    verdict = "yes" if 25 <= med <= 100 else ("partly" if 25 <= top <= 200 else "no")
    return (name, verdict, f"median over cases of max|F_n*| {med:.3g}, largest {top:.3g} ({top / UNDISTURBED_PEAK:.2g} x 20)")


def trends(df, details=None):
    """One row per finding and measure: the verdicts of its comparisons counted (all, the seed's
    own cases, the cases beyond the seed), and the finding on the peak level (an extreme of the
    window: no interval)."""
    det = trend_details(df) if details is None else details
    rows = []
    for finding, _, measures in FINDINGS:
        for measure, kind, _ in measures:
            g = det[(det.finding == finding) & (det.measure == measure)]
            v = g.verdict.values
            rows.append(dict(finding=finding, measure=measure, kind=kind, verdict=_overall(v), all_cases=_counts(v),
                             seed_cases=_counts(g[g.in_seed.astype(bool)].verdict.values),
                             beyond_seed=_counts(g[~g.in_seed.astype(bool)].verdict.values)))
    name, verdict, numbers = trend_peak_level(df)
    rows.append(dict(finding=name, measure="largest |F_n*| of the window (no interval)", kind="peak", verdict=verdict,
                     all_cases=numbers, seed_cases="", beyond_seed=""))
    return pd.DataFrame(rows)


def _with_interval(df, name, fmt="{:.3g}"):
    c = column(name)
    return [f"{fmt.format(v)} [{fmt.format(lo)}, {fmt.format(hi)}]" if np.isfinite(lo) else fmt.format(v)
            for v, lo, hi in zip(df[c], df[f"{c}_lo"], df[f"{c}_hi"])]


#: the statistics of the compact Markdown summary, "value [95 % interval]"
SUMMARY_MD = ("mean", "std", "p0_1", "p1", "p99", "p99_9", "P_gt10", "P_lt10", "P_gt30", "P_lt30",
              "tail_shape_tensile", "tail_shape_compressive", "collision_rate")


def summary_markdown(df):
    """The summary as Markdown: the case, its batching, stationarity and the main statistics with
    their intervals (every column, with the standard errors, is in the CSV)."""
    out = df[["case", "samples", "stats_t_star", "tau_int", "batch", "n_batches", "stationary"]].copy()
    for name in SUMMARY_MD:
        out[column(name)] = _with_interval(df, name)
    out["Fn_min"], out["Fn_max"] = df.Fn_min, df.Fn_max
    return out


def write(df, csv, md, title, md_df=None, note=""):
    df.to_csv(csv, index=False, float_format="%.6g")
    with open(md, "w") as fh:
        fh.write(f"# {title}\n\n" + (note + "\n\n" if note else "") + ncread.markdown(df if md_df is None else md_df))


SUMMARY_NOTE = (f"Values [{uncertainty.LEVEL:.0%} interval]: batch means over time (blocks of `statistics.block` "
                f"merged into batches of at least {uncertainty.BATCH_FACTOR:g} integral times `tau_int` of F_n*, "
                "measured from the samples; delete-one-batch jackknife, Student t). `stationary`: the two halves "
                f"of the window agree on every statistic at the family-wise level {DRIFT_LEVEL:.4f} (Bonferroni), "
                "else the drifting statistics. Tail masses and the collision rate keep at least the Poisson error "
                "of their count; a percentile has no interval where a batch holds fewer than "
                f"{statistics.MIN_BEYOND:g} values beyond it. Tail shape: E[Y^2]/(2 E[Y]^2) of the excess over "
                f"the 90th (10th) percentile, 1 for an exponential tail, {statistics.gaussian_tail_shape():.3f} "
                "for a Gaussian.")


def main(inputs, out):
    df = summary(inputs)
    drifting = df[~df.stationary.astype(str).str.startswith(("yes", "untested"))] if len(df) else df
    note = SUMMARY_NOTE + ("\n\nStill drifting: " + "; ".join(f"{r.case} ({r.stationary})" for r in drifting.itertuples())
                           if len(drifting) else "")
    write(df, out["summary_csv"], out["summary_md"], "Normal contact force F_n* per case",
          md_df=summary_markdown(df) if len(df) else df, note=note)
    det = trend_details(df)
    det.to_csv(out["trends_detail_csv"], index=False, float_format="%.6g")
    tr = trends(df, det)
    write(tr, out["trends_csv"], out["trends_md"], "Findings of the seed against this run",
          note="Verdict per comparison: **yes** when the 95 % interval of the difference excludes zero in the "
               "seed's direction, **no** when it excludes zero the other way, **unresolved** otherwise; "
               "`seed_cases` counts the comparisons among the cases the seed ran, `beyond_seed` those with "
               "phi = 0.093 in a contraction (not in the seed). Every comparison: `trends_detail.csv`.")
    with open(out["trends_md"], "a") as fh:
        fh.write("\n## Every comparison\n\n" + ncread.markdown(det))


smk = globals().get("snakemake")  # set when Snakemake runs this as a script:
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main(list(smk.input), dict(smk.output.items()))
