"""The study's report for the repository: ``docs/results-default.md`` (generated) from the tables of
rule ``tables`` and ``breakage_outlook`` and the run files (cost, Mach number, integral times, and
the provenance: the profile of the runs read from their own resolved cases, their seeds and the
commits that made them; runs whose settings differ in more than the study axes and the seed are
refused, naming both files), with the tables' CSV and the figures copied beside it
(``docs/data/default-study/``, ``docs/figures/``). Only reading and counting here: every estimate
is made by the table scripts."""
import datetime
import os
import shutil
import subprocess
import sys
from statistics import NormalDist

import numpy as np
import pandas as pd

import ncread
import provenance

#: the findings of the trend table in the report's words (finding column of tables.FINDINGS)
VERDICT_WORDS = {w: f"**{w}**" for w in ("yes", "no", "unresolved", "untestable", "mixed")}
#: the case keys that differ between the study's runs by design
STUDY_AXES = ("agglomerate", "phi", "h_over_H", "seed")


def run_facts(paths):
    """Per run: case, wall seconds, largest Mach number, status, seed, commit and resolved case
    (``_case``), from the files; runs whose resolved cases differ in more than :data:`STUDY_AXES`
    are refused (``provenance.SettingsMismatch``, naming both files)."""
    rows = []
    for p in paths:
        with ncread.open_case(p) as ds:
            case = provenance.resolved_case(ds, p)
            rows.append(dict(case=ncread.name_of(p), wall_time_s=float(ds.attrs.get("wall_time_s", np.nan)),
                             mach_max=float(ds.mach_max.max()) if "mach_max" in ds else np.nan,
                             status=str(ds.attrs.get("status")), code_version=str(ds.attrs.get("code_version", "")),
                             code_commit=str(ds.attrs.get("code_commit", "unknown")), seed=ncread.seed_of(ds),
                             phi=ncread.point_of(ds)[1], _case=case, _path=str(p)))
    for r in rows[1:]:
        provenance.check_same(rows[0]["_case"], rows[0]["_path"], r["_case"], r["_path"], allowed=STUDY_AXES,
                              what="runs of one study")
    return pd.DataFrame(rows)


def _profile_line(facts, summary):
    """The profile of the runs read, from their own resolved cases."""
    if facts.empty:
        return "Profile: no runs."
    p = provenance.profile_of(list(facts._case), STUDY_AXES)
    seeds = sorted(set(facts.seed))
    return (f"Profile of the runs (their resolved cases, `case_yaml`): a = {p.get('resolution.a')}, "
            f"{p.get('resolution.steps_per_shear_time')} steps per 1/γ̇w, {p.get('ibm.n_iter')} forcing pass(es), "
            f"{p.get('precision')}, initial flow {p.get('initial_flow')}, agglomerates starting "
            f"{p.get('initial_agglomerate_motion')} (`initial_agglomerate_motion`), {p.get('time.spinup')}/γ̇w of "
            f"spin-up and {p.get('time.stats')}/γ̇w of statistics per run, lubrication prefactor "
            f"{p.get('interactions.prefactor')}, Mach cap {p.get('mach_cap')}; seeds {', '.join(map(str, seeds))} "
            f"({', '.join(map(str, sorted(set(summary.replicas.astype(int)))))} replica(s) per point). Runs made by commit(s) "
            f"{', '.join(sorted(set(facts.code_commit)))} (solver version {', '.join(sorted(set(facts.code_version)))}).")


def _commit(root):
    try:
        return subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _finding_lines(trends):
    lines = []
    for finding, g in trends.groupby("finding", sort=False):
        parts = [f"{r.measure} ({r.kind}): {VERDICT_WORDS.get(r.verdict, r.verdict)}, {r.all_cases}"
                 for r in g.itertuples()]
        lines.append(f"- {finding}: " + "; ".join(parts))
    return lines


#: the seed's claims on the contact forces, in this project's words, and the finding of the trend
#: table (``tables.FINDINGS``, ``tables.trend_peak_level``) that judges each
SEED_CLAIMS = (
    ("Doublets feel narrower force distributions than triplets and quadruplets (uniform channel; the "
     "seed's Figs 5 and 6)", "doublets have narrower PDFs than triplets and quadruplets (uniform channel)"),
    ("Contact forces peak at |F_n*| of about 50, against about 20 that the wall shear alone would give",
     "peak |F_n*| of order 50 (against ~20 from the undisturbed wall shear)"),
    ("The contractions widen the distributions of F_n*", "contractions widen the PDFs"),
    ("The tails widen as φ grows", "tails of the PDF lie higher at higher phi (both ends)"),
    ("In the contractions the tails of triplets and quadruplets turn from Gaussian toward exponential",
     "contractions turn the tails of triplets and quadruplets from Gaussian toward exponential"),
)


def _combine(verdicts):
    """One word for a set of verdicts: the verdict they share, else 'mixed' with the counts."""
    v = [x for x in verdicts if isinstance(x, str) and x]
    if not v:
        return "not tested"
    if len(set(v)) == 1:
        return v[0]
    counts = ", ".join(f"{v.count(w)} {w}" for w in ("yes", "no", "unresolved", "untestable", "mixed") if v.count(w))
    return f"mixed ({counts})"


def _by_kind(rows, column):
    """'kind: verdict' per kind of measure (tail, body, shape, peak) of a finding's rows."""
    parts = []
    for kind, g in rows.groupby("kind", sort=False):
        parts.append(f"{kind}: {_combine(list(g[column]))}")
    return "; ".join(parts) if parts else "not tested"


def _seed_table(trends, resolution=None):
    """Each claim of the seed on the contact forces beside this project's verdict at a = 3 (the
    trend table, per kind of measure) and at a = 6 (``docs/data/resolution-verdicts.csv`` of
    ``snakemake resolution``, where it has been run: its four points only)."""
    lines = ["## Against the seed", "",
             "Each claim of the seed's results on the contact forces (in this project's words) beside the verdict "
             "of this study at a = 3 (every comparison of the trend table, per kind of measure: tail, body, tail "
             "shape, peak level) and at a = 6 (the resolution check, `docs/resolution.md`: its four points only). "
             "**yes** confirms the claim with 95 % intervals, **no** contradicts it, **unresolved**: the interval "
             "holds zero, **untestable**: a point without replicas.", "",
             "| the seed's claim | a = 3 (this study) | a = 6 (resolution check) |", "|---|---|---|"]
    has6 = resolution is not None and not resolution.empty and "verdict_a6" in resolution
    for claim, finding in SEED_CLAIMS:
        g = trends[trends.finding == finding]
        if has6:
            r6 = resolution[resolution.finding == finding]
            at6 = _by_kind(r6, "verdict_a6") if len(r6) else "not in the check"
        else:
            at6 = "not run"
        lines.append(f"| {claim} | {_by_kind(g, 'verdict')} | {at6} |")
    return lines + [""]


def _design_lines(details):
    """What the runs could see, per finding, and what would resolve the comparisons they left
    unresolved (``tables.trend_details``: ``smallest_seen``, ``replicas_to_resolve``,
    ``seed_design_z``)."""
    if details is None or details.empty or "replicas_to_resolve" not in details:
        return []
    z = float(NormalDist().inv_cdf(0.975))
    lines = ["## What the runs could see, and what would resolve the rest", "",
             "Per comparison with an interval (both points with replicas): the smallest difference its 95 % "
             "interval could tell from zero (t × se), the replicas per point of the same window at which the "
             "difference measured would be resolved (each point's replica spread taken as known; "
             "`solver.stats.uncertainty.design_for`), and whether the seed's own design, one run of 150/γ̇w per "
             f"case, would have had a standard error small enough (|difference| > {z:.2f} se; that design "
             "gives no interval of its own: with one run per case a verdict is untestable).", ""]
    has = details[np.isfinite(details.smallest_seen.astype(float))]
    if has.empty:
        return lines + ["No comparison has an interval (every point has one replica).", ""]
    for finding, g in has.groupby("finding", sort=False):
        un = g[g.verdict == "unresolved"]
        need = un.replicas_to_resolve.astype(float)
        seed_ok = int((g.seed_design_z.abs() > z).sum())
        part = (f"- {finding}: {len(g)} comparisons with an interval, {len(un)} unresolved"
                + (f"; these would need {int(np.nanmin(need))}–{int(np.nanmax(need))} replicas per point "
                   f"(median {np.nanmedian(need):.0f})" if np.isfinite(need).any() else "")
                + (f", {int((~np.isfinite(need)).sum())} more than 1000 (a difference near zero)"
                   if len(un) and (~np.isfinite(need)).any() else "")
                + f"; the seed's design would have resolved {seed_ok} of the {len(g)}.")
        lines.append(part)
    lines += ["", "| finding | comparison | measure | difference | smallest seen | replicas to resolve | "
              "seed design: difference / se |", "|---|---|---|---|---|---|---|"]
    for r in has[has.verdict == "unresolved"].itertuples():
        need = f"{r.replicas_to_resolve:.0f}" if np.isfinite(r.replicas_to_resolve) else "> 1000"
        lines.append(f"| {r.finding} | {r.comparison} | {r.measure} | {r.difference:.3g} | {r.smallest_seen:.3g} | "
                     f"{need} | {r.seed_design_z:.2f} |")
    return lines + [""]


def _overlay_words(overlays):
    """The command that made the report and the study it reads: ``config/config.yaml`` with the
    ``--configfile`` overlays deep-merged over it (none: the default study itself)."""
    extra = [f for f in overlays if f != "config/config.yaml"]
    if not extra:
        return "`snakemake --cores 2 results_doc`", "`snakemake --cores 2` with `config/config.yaml`", ""
    files, named = " ".join(extra), ", ".join(f"`{f}`" for f in extra)
    return (f"`snakemake --cores 2 results_doc --configfile {files}`",
            f"`snakemake --cores 2 --configfile {files}` (`config/config.yaml` with {named} merged over it)",
            f" with {named}")


def document(facts, summary, trends, commit, date, details=None, resolution=None, overlays=()):
    """The Markdown text of the report (``resolution``: the resolution check's verdicts by radius,
    where it has been run; ``overlays``: the ``--configfile`` files of the run, relative to the
    repository, named in the title and the command)."""
    n = len(facts)
    wall = facts.wall_time_s
    by_phi = facts.groupby("phi").wall_time_s.mean()
    worst = facts.loc[facts.mach_max.idxmax()] if n and facts.mach_max.notna().any() else None
    stat = summary.stationary.astype(str)
    drifting = summary[~stat.str.startswith(("yes", "untested"))]
    made_by, study, title = _overlay_words(list(overlays))
    lines = [
        f"# The default study{title} ({date})", "",
        f"Generated by {made_by} (workflow/scripts/results_doc.py) from the run files and "
        f"the tables of {study}; do not edit by hand.", "",
        _profile_line(facts, summary) + f" Report made at commit {commit}.", "",
        f"**Cost: {wall.sum():.0f} s of one-thread solver jobs for {n} runs** ({wall.min():.0f}–{wall.max():.0f} s "
        f"each; mean " + ", ".join(f"{v:.0f} s at φ = {k:g}" for k, v in by_phi.items()) +
        f"), {wall.sum() / 3600:.2f} one-thread hours (`wall_time_s` of the netCDF files). These were measured on a "
        "machine shared with the session's other work: compare them with the quiet-machine timings of "
        "`docs/performance.md`, not with each other.", "",
    ]
    if worst is not None:
        lines += [f"Largest local Mach number: {worst.mach_max:.3f} ({worst.case}), against the cap "
                  f"{provenance.profile_of(list(facts._case), STUDY_AXES).get('mach_cap')}.", ""]
    lines += [
        f"Integral time of F_n* (from the samples): {summary.tau_int.min():.2g}–{summary.tau_int.max():.2g}/γ̇w; "
        f"batches of 8 integral times in one run: {int(summary.n_batches.min())}–{int(summary.n_batches.max())} "
        f"(too few for an interval inside one run); the intervals come from {_replica_words(summary)}. "
        f"Spin-up check (`detect_equilibration` on the contact-averaged F_n*): equilibrated from t* = "
        f"{summary.equilibrated_t_star.min():.3g}–{summary.equilibrated_t_star.max():.3g} against the spin-up "
        f"of {provenance.profile_of(list(facts._case), STUDY_AXES).get('time.spinup')}/γ̇w. "
        f"Stationarity (two halves of each replica's window agree): {int((stat == 'yes').sum())} of "
        f"{len(summary)} points yes, "
        f"{int(stat.str.startswith('untested').sum())} untested (too few batches per half), {len(drifting)} drifting"
        + (" (" + "; ".join(f"{r.case}: {r.stationary}" for r in drifting.itertuples()) + ")" if len(drifting) else "")
        + ".", "",
        "## The seed's findings", "",
        "Verdict per comparison: **yes** when the 95 % interval of the difference excludes zero in the seed's "
        "direction, **no** when it excludes zero the other way, **unresolved** when it holds zero, **untestable** "
        "when a point has no interval (one replica); the tails are judged on counted events (exceedance episodes "
        "per agglomerate per 1/γ̇w) and block maxima (`results/tables/trends.md`, every comparison in "
        "`docs/data/default-study/trends_detail.csv`).", "",
        *_finding_lines(trends), "",
        *_seed_table(trends, resolution),
        *_design_lines(details),
        "## Tables", "",
        "Summary per point (values [95 % interval across the replicas]): `docs/data/default-study/summary.csv` "
        "(every statistic with its interval and standard error); trends: `trends.csv`; breakage outlook from the first passages: "
        "`breakage.csv`. Figures: `docs/figures/fig2.png` … `fig6.png` (Fig. 6 with 95 % bands), "
        "`docs/figures/breakage_rate.png`.", "",
        "| point | replicas | τ_int | stationary | mean | std | 1–99 % width | 0.1–99.9 % width | episodes F_n* > 30 "
        "per agglomerate per 1/γ̇w | mean block maximum of |F_n*| | max |F_n*| |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def iv(r, c, fmt="{:.3g}"):
        v, lo, hi = getattr(r, c), getattr(r, f"{c}_lo"), getattr(r, f"{c}_hi")
        return fmt.format(v) + (f" [{fmt.format(lo)}, {fmt.format(hi)}]" if np.isfinite(lo) else "")

    for r in summary.itertuples():
        lines.append(f"| {r.case} | {r.replicas} | {r.tau_int:.2g} | {r.stationary} | {iv(r, 'Fn_mean')} | "
                     f"{iv(r, 'Fn_std')} | {iv(r, 'Fn_width_1_99')} | {iv(r, 'Fn_width_0_1_99_9')} | "
                     f"{iv(r, 'rate_gt30', '{:.2g}')} | {iv(r, 'blockmax_abs_mean')} | "
                     f"{max(abs(r.Fn_min), abs(r.Fn_max)):.3g} |")
    return "\n".join(lines) + "\n"


def _replica_words(summary):
    r = sorted(set(summary.replicas.astype(int)))
    if r == [1]:
        return "nowhere: one replica per point (R = 1), every comparison is untestable"
    return f"{', '.join(map(str, r))} replicas per point (Student t, R - 1 degrees of freedom)"


def main(inp, out, params):
    facts = run_facts(inp["runs"])
    summary = pd.read_csv(inp["summary"])
    trends = pd.read_csv(inp["trends"])
    details = pd.read_csv(inp["trends_detail"])
    root = params.get("root", ".")
    res_path = params.get("resolution_verdicts") or os.path.join(root, "docs", "data", "resolution-verdicts.csv")
    resolution = pd.read_csv(res_path) if os.path.exists(res_path) else None
    overlays = [os.path.relpath(os.path.abspath(f), root) if os.path.abspath(f).startswith(os.path.abspath(root))
                else str(f) for f in params.get("configfiles", [])]
    text = document(facts, summary, trends, _commit(root), datetime.date.today().isoformat(), details, resolution,
                    overlays)
    os.makedirs(os.path.dirname(out["doc"]), exist_ok=True)
    with open(out["doc"], "w") as fh:
        fh.write(text)
    for key in ("summary", "trends", "trends_detail", "breakage"):
        shutil.copyfile(inp[key], out[f"{key}_csv"])
    for src, dst in zip(inp["figures"], out["figures"]):
        shutil.copyfile(src, dst)


smk = globals().get("snakemake")  # set when Snakemake runs this as a script
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main({k: (list(v) if k in ("runs", "figures") else v) for k, v in smk.input.items()},
         {k: (list(v) if k == "figures" else v) for k, v in smk.output.items()}, dict(smk.params))
