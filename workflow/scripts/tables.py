"""Tables of the particle-laden runs, from the netCDF files only: per run (``summary_runs.csv``:
every pooled statistic with its batch-means interval inside the run, a description), per study
point (``summary.csv``: the replicas of the point, every statistic, event rate and block maximum
with its 95 % interval across the replicas, Student t with R - 1 degrees of freedom; none where
R = 1) and the trend table that judges each finding of the seed's Results by differences of the
points' intervals: yes / no / unresolved / untestable. Each run's resolved case (``case_yaml``)
is read: replicas must agree in everything but the seed, compared points in everything but the
compared axis, else the table is refused naming both files (``provenance.py``). The estimators are
in the solver package (``solver/stats/``); this script only reads and tabulates."""
import sys

import numpy as np
import pandas as pd

import ncread
import provenance
from solver.stats import contact_statistics as statistics
from solver.stats import replicas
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


def _run_values(ds, row):
    """(values, counts) of :func:`solver.stats.replicas.run_values` of a run (NaN event rates and
    block maxima for a file without them)."""
    parts = ncread.block_parts(ds)
    if parts is None:
        return {k: np.nan for k in replicas.POINT_NAMES}, {"_n": 0.0, "_exposure": np.nan}
    n_blocks = parts.shape[0]
    ep = ncread.episodes(ds)
    bm = ncread.block_agg_max(ds)
    ep = np.full((n_blocks, 2, len(statistics.EPISODE_X)), np.nan) if ep is None else ep
    bm = np.full((n_blocks, 2, 1), np.nan) if bm is None else bm
    values, counts = replicas.run_values(ds["Fn_star_bin_edges"].values, parts, ep, bm, max(row["n_agglomerates"], 1),
                                         float(ds.attrs.get("steps_per_shear_time", np.nan)))
    for name in statistics.STAT_NAMES:  # within-bin interpolation may overshoot the run's true extremes
        if name.startswith("p"):
            values[name] = float(np.clip(values[name], row["Fn_min"], row["Fn_max"]))
    return values, counts


def _equilibrated(ds):
    """t* from which the contact-averaged F_n* of the whole run is equilibrated
    (:func:`solver.stats.uncertainty.detect_equilibration` on the samples), NaN without samples."""
    if "Fn_star" not in ds or ds.sizes.get("contact", 0) == 0 or ds.sizes.get("time", 0) < 16:
        return np.nan
    t = ds["t_star"].values.astype(float)
    x = np.nanmean(ds["Fn_star"].values.astype(float), axis=1)
    keep = np.isfinite(x)
    t0, _, _ = uncertainty.detect_equilibration(x[keep], float(np.median(np.diff(t))))
    return float(t[keep][0] + t0) if np.isfinite(t0) else np.nan


def case_row(path):
    """The row of one run (None for a single-phase run) with, under private keys, its resolved
    case (``_case``) and statistics (``_runstats``) for the point table."""
    with ncread.open_case(path) as ds:
        if "Fn_star_counts" not in ds:  # single-phase: no contacts
            return None
        agg, phi, h = ncread.point_of(ds)
        case = provenance.resolved_case(ds, path)
        row = dict(case=ncread.name_of(path), agglomerate=agg, phi=phi, h_over_H=h, seed=ncread.seed_of(ds),
                   code_commit=str(ds.attrs.get("code_commit", "unknown")), _case=case, _path=str(path),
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
        row["_runstats"] = _run_values(ds, row)
        row.update({k: v for k, v in row["_runstats"][0].items() if k not in statistics.STAT_NAMES})
        row.update(equilibrated_t_star=_equilibrated(ds), wall_time_s=float(ds.attrs.get("wall_time_s", np.nan)),
                   mlups=float(ds.attrs.get("mlups", np.nan)), status=str(ds.attrs.get("status", "")))
    return row


def runs(paths):
    """One row per particle-laden run (its statistics with batch-means intervals inside the run)."""
    return pd.DataFrame([r for r in map(case_row, paths) if r is not None])


#: the axes of a study point (case keys)
POINT_AXES = ("agglomerate", "phi", "h_over_H")


def _point_row(g, axes):
    """The row of one point from the rows ``g`` of its replicas: every statistic of
    ``solver.stats.replicas.POINT_NAMES`` with its interval across the replicas."""
    first = g.iloc[0]
    for _, r in g.iloc[1:].iterrows():
        provenance.check_same(first._case, first._path, r._case, r._path, allowed=axes, ignore=provenance.OPERATIONAL
                              + ("seed",), what="replicas of one point")
    seeds = list(g.seed)
    if len(set(seeds)) < len(seeds):
        dup = g[g.seed.duplicated(keep=False)]._path.tolist()
        raise provenance.SettingsMismatch(f"{dup[0]} and {dup[1]} are replicas of one point with the same seed "
                                          f"{g[g.seed.duplicated()].seed.iloc[0]}: the same run twice")
    est = replicas.point_intervals(list(g["_runstats"]))
    R = len(g)
    row = dict(case=first.case, agglomerate=first.agglomerate, phi=first.phi, h_over_H=first.h_over_H,
               replicas=R, seeds=",".join(str(x) for x in seeds), runs=",".join(g.case),
               interval_from=(f"replicas (Student t, {R - 1} dof)" if R > 1 else
                              "none: one run (R = 1; batch means inside one run do not hold their coverage)"),
               n_agglomerates=g.n_agglomerates.mean(), contacts=g.contacts.mean(), samples=g.samples.sum(),
               stats_t_star=first.stats_t_star, Fn_min=g.Fn_min.min(), Fn_max=g.Fn_max.max(),
               tau_int=g.tau_int.max(), n_batches=g.n_batches.min(),
               stationary="yes" if (g.stationary == "yes").all() else "; ".join(sorted(set(g.stationary))),
               equilibrated_t_star=g.equilibrated_t_star.max(), tensile_tail=first.tensile_tail,
               compressive_tail=first.compressive_tail, wall_time_s=g.wall_time_s.sum(),
               status="complete" if (g.status == "complete").all() else ",".join(sorted(set(g.status))),
               code_commit=",".join(sorted(set(g.code_commit))), _case=first._case, _path=first._path)
    for name, iv in est.items():
        c = column(name)
        row.update({c: iv.value, f"{c}_lo": iv.lo, f"{c}_hi": iv.hi, f"{c}_se": iv.se})
    row["interval_dof"] = est["mean"].dof
    return row


def summary(paths_or_runs, axes=POINT_AXES):
    """One row per study point (the runs with the same values of ``axes``, the replicas) with the
    replica count and every statistic's interval across the replicas; a point whose replicas
    differ in their resolved settings (other than the seed), or repeat a seed, is refused naming
    both files."""
    df = paths_or_runs if isinstance(paths_or_runs, pd.DataFrame) else runs(paths_or_runs)
    if df.empty:
        return df
    keys = [f"_axis{i}" for i in range(len(axes))]
    df = df.assign(**{k: [repr(provenance.under(c, a)) for c in df._case] for k, a in zip(keys, axes)})
    rows = [_point_row(g.sort_values("case", key=lambda c: c.str.len()), axes)
            for _, g in df.groupby(keys, sort=False)]
    return pd.DataFrame(rows)


# -- the trend table: each finding of the seed judged by differences with intervals -----------------
#: the seed's cases: all three phi in the uniform channel, phi = 0.031 and 0.062 in the contractions
SEED_PHI_CONTRACTED = (0.031, 0.062)
#: the tails judged on counted events: exceedance episodes per agglomerate per 1/gamma_w (the pooled
#: tail masses P_gt / P_lt count steps x contacts and stay a description in the summary)
TAIL_RATES = (tuple(f"rate_gt{x:g}" for x in statistics.TAIL_X) + tuple(f"rate_lt{x:g}" for x in statistics.TAIL_X))
#: [(measure, kind, direction)] of the findings on the width of the PDF
WIDEN = [*((m, "tail", +1) for m in TAIL_RATES), ("blockmax_tensile_mean", "tail", +1),
         ("blockmax_compressive_mean", "tail", +1), ("p99_9", "tail", +1), ("p0_1", "tail", -1),
         ("width_0_1_99_9", "tail", +1), ("std", "body", +1), ("width_1_99", "body", +1)]
#: measures of the compressive tail (the seed's exception)
COMPRESSIVE = ("rate_lt", "p0_1", "blockmax_compressive")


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
    return label == "doublet h/H=0.3: phi 0.031 -> 0.062" and measure.startswith(COMPRESSIVE)


#: (finding, comparison generator, the axis it compares, [(measure, kind, direction)])
FINDINGS = (
    ("tails of the PDF lie higher at higher phi (both ends)", _phi_pairs, "phi", WIDEN),
    ("doublets have narrower PDFs than triplets and quadruplets (uniform channel)", _shape_pairs, "agglomerate",
     [("width_0_1_99_9", "tail", +1), ("rate_gt20", "tail", +1), ("rate_lt20", "tail", +1),
      ("blockmax_abs_mean", "tail", +1), ("std", "body", +1), ("width_1_99", "body", +1)]),
    ("contractions widen the PDFs", _contraction_pairs, "h_over_H", WIDEN),
    ("contractions turn the tails of triplets and quadruplets from Gaussian toward exponential",
     lambda df: _contraction_pairs(df, ("triplet", "quadruplet"), strongest=True), "h_over_H",
     [("tail_shape_tensile", "shape", +1), ("tail_shape_compressive", "shape", +1)]),
)


def _check_pair(a, b, axis):
    """Refuse (naming both files) a comparison of two points whose resolved cases differ in more
    than ``axis`` (and the seed: replicas are compared as points)."""
    ca, cb = a.get("_case"), b.get("_case")
    if isinstance(ca, dict) and isinstance(cb, dict):
        provenance.check_same(ca, a.get("_path"), cb, b.get("_path"), allowed=(axis,),
                              ignore=provenance.OPERATIONAL + ("seed",), what=f"compared along {axis}")


#: the seed's statistics window, 1/gamma_w (one run of 50 + 150/gamma_w per case)
SEED_WINDOW = 150.0


def trend_details(df):
    """One row per finding, measure and comparison: the difference (second - first case) with its
    interval (solver.stats.uncertainty.difference) and the verdict (solver.stats.uncertainty.verdict) against
    the seed's direction; ``in_seed`` False where the comparison involves a case the seed did not
    run (phi = 0.093 in a contraction); and what the study asks (solver.stats.uncertainty.design_for):
    ``smallest_seen`` the smallest difference the interval could tell from zero,
    ``replicas_to_resolve`` the replicas per point of the same window that would resolve the
    difference measured, ``seed_design_z`` the difference over the standard error of one run per
    point of :data:`SEED_WINDOW` (the seed's design)."""
    rows = []
    for finding, pairs, axis, measures in FINDINGS:
        for label, a, b in pairs(df):
            _check_pair(a, b, axis)
            for measure, kind, direction in measures:
                if _seed_exception(label, measure):
                    direction, note = -direction, "seed: the exception (compressive higher at phi 0.031)"
                else:
                    note = ""
                ib, ia = interval_of(b, measure), interval_of(a, measure)
                d = uncertainty.difference(ib, ia)
                des = uncertainty.design_for(ib, ia, a.get("stats_t_star", np.nan), SEED_WINDOW)
                rows.append(dict(finding=finding, measure=measure, kind=kind, comparison=label,
                                 in_seed=in_seed(a) and in_seed(b), expected="+" if direction > 0 else "-",
                                 first=a[column(measure)], second=b[column(measure)], difference=d.value,
                                 lo=d.lo, hi=d.hi, verdict=uncertainty.verdict(d, direction),
                                 smallest_seen=des.half_width, replicas_to_resolve=des.replicas,
                                 seed_design_z=des.seed_z, note=note))
    return pd.DataFrame(rows, columns=["finding", "measure", "kind", "comparison", "in_seed", "expected", "first",
                                       "second", "difference", "lo", "hi", "verdict", "smallest_seen",
                                       "replicas_to_resolve", "seed_design_z", "note"])


def _counts(v):
    """The verdicts counted by kind (solver.stats.uncertainty.VERDICTS)."""
    v = np.asarray(v)
    n = len(v)
    if n == 0:
        return "none"
    return ", ".join(f"{(v == w).sum()} {w}" for w in uncertainty.VERDICTS) + f" of {n}"


def _overall(v):
    if len(v) == 0:
        return "not tested (no such cases)"
    for word in uncertainty.VERDICTS:
        if (v == word).all():
            return word
    return "mixed"


def trend_peak_level(df):
    """The peak level judged per point on the block maxima: the mean over agglomerates and time
    blocks of the largest |F_n*| of an agglomerate in a block, with its interval across the
    replicas, against the undisturbed wall-shear level 20 (yes: above it; untestable: no interval);
    (finding, overall verdict, the verdicts counted with the median block maximum and the largest
    |F_n*| of the windows as a description)."""
    name = "peak |F_n*| of order 50 (against ~20 from the undisturbed wall shear)"
    if df.empty or "blockmax_abs_mean" not in df or not np.isfinite(df.blockmax_abs_mean).any():
        return (name, "not tested (no such cases)", "")
    v = np.array([uncertainty.verdict(uncertainty.difference(interval_of(r, "blockmax_abs_mean"), _LEVEL_20), +1)
                  for _, r in df.iterrows()])
    peaks = np.maximum(df.Fn_max.abs(), df.Fn_min.abs())
    return (name, _overall(v), f"{_counts(v)}; median over points of the mean block maximum of |F_n*| "
            f"{np.nanmedian(df.blockmax_abs_mean):.3g}; largest |F_n*| of a window (no interval) {np.nanmax(peaks):.3g}")


#: the undisturbed level as an exact "estimate" (no error: its interval is the point itself)
_LEVEL_20 = uncertainty.Interval(UNDISTURBED_PEAK, 0.0, np.inf, UNDISTURBED_PEAK, UNDISTURBED_PEAK)


def trends(df, details=None):
    """One row per finding and measure: the verdicts of its comparisons counted (all, the seed's
    own cases, the cases beyond the seed), and the finding on the peak level (an extreme of the
    window: no interval)."""
    det = trend_details(df) if details is None else details
    rows = []
    for finding, _, _, measures in FINDINGS:
        for measure, kind, _ in measures:
            g = det[(det.finding == finding) & (det.measure == measure)]
            v = g.verdict.values
            rows.append(dict(finding=finding, measure=measure, kind=kind, verdict=_overall(v), all_cases=_counts(v),
                             seed_cases=_counts(g[g.in_seed.astype(bool)].verdict.values),
                             beyond_seed=_counts(g[~g.in_seed.astype(bool)].verdict.values)))
    name, verdict, numbers = trend_peak_level(df)
    rows.append(dict(finding=name, measure="blockmax_abs_mean - 20", kind="peak", verdict=verdict,
                     all_cases=numbers, seed_cases="", beyond_seed=""))
    return pd.DataFrame(rows)


def _with_interval(df, name, fmt="{:.3g}"):
    c = column(name)
    return [f"{fmt.format(v)} [{fmt.format(lo)}, {fmt.format(hi)}]" if np.isfinite(lo) else fmt.format(v)
            for v, lo, hi in zip(df[c], df[f"{c}_lo"], df[f"{c}_hi"])]


#: the statistics of the compact Markdown summary, "value [95 % interval]"
SUMMARY_MD = ("mean", "std", "p0_1", "p1", "p99", "p99_9", "rate_gt10", "rate_lt10", "rate_gt30", "rate_lt30",
              "blockmax_abs_mean", "tail_shape_tensile", "tail_shape_compressive", "collision_rate")


def summary_markdown(df):
    """The point summary as Markdown: the point, its replicas, where its intervals come from and
    the main statistics with them (every column, with the standard errors, is in the CSV)."""
    out = df[["case", "replicas", "seeds", "interval_from", "samples", "stats_t_star", "tau_int", "stationary"]].copy()
    for name in SUMMARY_MD:
        out[column(name)] = _with_interval(df, name)
    out["Fn_min"], out["Fn_max"] = df.Fn_min, df.Fn_max
    return out


def public(df):
    """The table without its private columns (``_case``, ``_path``, ``_runstats``)."""
    return df[[c for c in df.columns if not str(c).startswith("_")]]


def write(df, csv, md, title, md_df=None, note=""):
    public(df).to_csv(csv, index=False, float_format="%.6g")
    with open(md, "w") as fh:
        fh.write(f"# {title}\n\n" + (note + "\n\n" if note else "") + ncread.markdown(public(df if md_df is None else md_df)))


SUMMARY_NOTE = (f"One row per study point. Values [{uncertainty.LEVEL:.0%} interval]: the mean of the point's "
                "replicas (independent runs with the seeds `seeds`, each after its own spin-up) with the Student-t "
                "interval of the replica values, `replicas` - 1 degrees of freedom (`interval_from`); with one "
                "replica **no interval** (R = 1: the comparisons are untestable). Event rates `rate_gt<x>` / "
                "`rate_lt<x>`: declustered exceedance episodes of F_n* >= x / <= -x per agglomerate per 1/gamma_w "
                f"(a new episode after more than {statistics.EPISODE_GAP:g}/gamma_w below x); `blockmax_<side>_mean` "
                "/ `_p90`: the largest F_n*, -F_n* or |F_n*| of an agglomerate per time block of `statistics.block`, "
                "averaged (90th percentile) over blocks and agglomerates. Rates, tail masses and the collision rate "
                "keep at least the Poisson error of their pooled count. The pooled tail masses P_gt / P_lt (steps x "
                "contacts) are a description; the tails are judged on the event rates. `stationary`: the two "
                "halves of each replica's window agree (batch means, family-wise level "
                f"{DRIFT_LEVEL:.4f}); `equilibrated_t_star`: the latest start of the equilibrated part of a "
                "replica (contact-averaged F_n*, `detect_equilibration`), to be compared with the spin-up. Per "
                "run, with batch-means intervals inside the run (a description: with 1-4 batches they do not hold "
                "their coverage): `summary_runs.csv`.")


def main(inputs, out):
    per_run = runs(inputs)
    df = summary(per_run)
    drifting = df[~df.stationary.astype(str).str.startswith(("yes", "untested"))] if len(df) else df
    note = SUMMARY_NOTE + ("\n\nStill drifting: " + "; ".join(f"{r.case} ({r.stationary})" for r in drifting.itertuples())
                           if len(drifting) else "")
    write(df, out["summary_csv"], out["summary_md"], "Normal contact force F_n* per study point",
          md_df=summary_markdown(df) if len(df) else df, note=note)
    if "runs_csv" in out:
        public(per_run).to_csv(out["runs_csv"], index=False, float_format="%.6g")
    det = trend_details(df)
    det.to_csv(out["trends_detail_csv"], index=False, float_format="%.6g")
    tr = trends(df, det)
    write(tr, out["trends_csv"], out["trends_md"], "Findings of the seed against this run",
          note="Verdict per comparison, from the 95 % interval of the difference of the two points (each from its "
               "replicas): **yes** when it excludes zero in the seed's direction, **no** when it excludes zero the "
               "other way, **unresolved** when it holds zero, **untestable** when a point has no interval (one "
               "replica); `all_cases` counts each kind; `seed_cases` counts the comparisons among the cases the "
               "seed ran, `beyond_seed` those with phi = 0.093 in a contraction (not in the seed). Every "
               "comparison: `trends_detail.csv`.")
    with open(out["trends_md"], "a") as fh:
        fh.write("\n## Every comparison\n\n" + ncread.markdown(det))


smk = globals().get("snakemake")  # set when Snakemake runs this as a script:
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main(list(smk.input), dict(smk.output.items()))
