"""The breakage study with finite-strength bonds (target ``breakage``, ``config/breakage.yaml``):
counting only, from the netCDF of each case and of the default study's unbreakable run of the same
point. Per case, on a common window (the breakable run's, or the reference's if shorter) measured
in both runs from the end of the spin-up, when the bonds become active:

- the measured first-failure time of each parent (the first of its bonds' ``bond_failure_t_star``,
  ``contact_agglomerate``), censored at the window's end; the measured breakage rate per parent
  per 1/gamma_w (the first failures over the time the parents stayed intact in the window) with
  Garwood's exact 95 % Poisson interval (``solver.stats.uncertainty.poisson_rate_interval``);
- the outlook: the first passage of F_n* over the same threshold (= the strength) per parent in
  the unbreakable run (``first_passage_<mode>``), cut to the same window (a passage after its end
  censored there), with its rate and interval;
- both as Kaplan-Meier survival curves with 95 % log-log Greenwood bands, the two rates compared by
  the exact conditional binomial test (their ratio with its exact interval; verdict from the
  test, :func:`survival.differ`) and by the log-rank test, and again leaving out the first
  :data:`survival.EARLY` (the start-up transient), whose failures and passages are counted apart
  (``survival``);
- the resolved settings of the two runs (``case_yaml``) checked alike but for the bonds and the
  window (:data:`REFERENCE_AXES`), else refused naming both files;
- the fraction of intact parents at the end, the fragment-size counts at the end
  (``fragment_count``) and the failures by mode (``bond_failure_mode``).

Writes ``docs/breakage.md``, ``docs/data/breakage.csv`` and four figures (intact parents against
t*, the survival curves, fragment sizes at the end, x-z positions of the failures with the ridge
outline)."""
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import ncread  # noqa: E402
import provenance  # noqa: E402
import study  # noqa: E402
import survival  # noqa: E402
from solver.particles.bonds import MODES  # noqa: E402
from solver.stats import uncertainty  # noqa: E402

#: ``bond_failure_mode`` values (0: intact): 1 + the index of the mode in ``particles.bonds.MODES``
FAILURE_MODES = {k + 1: name for k, name in enumerate(MODES)}
FRAGMENT_SIZES = (1, 2, 3, 4)
#: the strength and the outlook's threshold are the same when within this relative distance
THRESHOLD_RTOL = 5e-3
#: where a breakable run and its unbreakable reference may differ: the bonds, and the window
#: (the reference's is the study's; the rates are per time at risk)
REFERENCE_AXES = ("bonds", "time.stats", "sampling.snapshots")
#: the default w/L of the ridge (solver/data/case.schema.yaml), used if the file does not say
W_OVER_L = 0.1

COLUMNS = (["case", "agglomerate", "phi", "h_over_H", "mode", "strength", "parents", "window_start",
            "window_length", "common_window", "failed_parents", "exposure", "rate", "rate_lo", "rate_hi",
            "failed_early", "outlook_case", "outlook_threshold", "outlook_window_length", "outlook_parents",
            "outlook_crossed", "outlook_exposure", "outlook_rate", "outlook_lo", "outlook_hi", "outlook_early",
            "rate_over_outlook", "ratio_lo", "ratio_hi", "p_rate", "p_logrank", "rates_differ",
            "p_rate_after_early", "rates_differ_after_early", "survival_end", "survival_end_lo", "survival_end_hi",
            "outlook_survival_end", "outlook_survival_end_lo", "outlook_survival_end_hi", "intact_fraction_end"]
           + [f"fragments_{s}" for s in FRAGMENT_SIZES]
           + [f"failures_{m}" for m in FAILURE_MODES.values()] + ["failures", "max_overlap_over_a", "code_commit", "reference_commit"])
#: the largest sphere overlap a contact may reach (the seed's bound for collisions, units of a)
OVERLAP_BOUND = 0.01
#: the columns of the comparison of the two runs, NaN without a reference
COMPARED = ("rate_over_outlook", "ratio_lo", "ratio_hi", "p_rate", "p_logrank", "p_rate_after_early",
            "outlook_survival_end", "outlook_survival_end_lo", "outlook_survival_end_hi")


# -- per case ------------------------------------------------------------------------------------
def n_parents(ds):
    """Number of parent agglomerates of a run."""
    if "agglomerate" in ds.sizes:
        return int(ds.sizes["agglomerate"])
    if "n_agglomerates" in ds.attrs:
        return int(ds.attrs["n_agglomerates"])
    parent = ds["contact_agglomerate"].values
    return int(parent.max()) + 1 if parent.size else 0


def parent_failure_times(failure_t, parent, n):
    """First failure t* of each of the ``n`` parents from the failure t* of their bonds
    (``failure_t`` per bond, NaN while intact; ``parent`` per bond): NaN for an intact parent."""
    first = np.full(n, np.nan)
    np.fmin.at(first, np.asarray(parent, dtype=int), np.asarray(failure_t, dtype=float))
    return first


def first_event_rate(durations, observed, level=uncertainty.LEVEL):
    """(events k, exposure, Interval of k / exposure) of first events per parent cut to a window
    (``survival.cut``): a parent is exposed from the window's start until its first event, or for
    the whole window if it had none in it."""
    k, exposure = int(np.sum(observed)), float(np.sum(durations))
    return k, exposure, uncertainty.poisson_rate_interval(k, exposure, level)


def intact_curve(ds):
    """(t*, fraction of parents whose bonds are all intact) at every sample, from ``bond_intact``."""
    n = n_parents(ds)
    parent = ds["contact_agglomerate"].values.astype(int)
    broken = (ds["bond_intact"].transpose("time", "contact").values == 0).astype(np.int64)
    owner = np.zeros((parent.size, n), dtype=np.int64)
    owner[np.arange(parent.size), parent] = 1
    intact = (broken @ owner) == 0
    return ds["t_star"].values.astype(float), intact.sum(axis=1) / n if n else np.full(intact.shape[0], np.nan)


def fragments_end(ds):
    """{fragment size: number of bodies of that size} at the last sample (``fragment_count``)."""
    last = ds["fragment_count"].transpose("time", "fragment_size").isel(time=-1)
    sizes = ds["fragment_size"].values.astype(int)
    got = dict(zip(sizes, last.values.astype(int)))
    return {s: int(got.get(s, 0)) for s in FRAGMENT_SIZES}


def failures_by_mode(ds):
    """{mode name: failed bonds} from ``bond_failure_mode``."""
    mode = ds["bond_failure_mode"].values.astype(int)
    return {name: int((mode == code).sum()) for code, name in FAILURE_MODES.items()}


def strength_of(ds, mode):
    """The finite strength of ``mode`` of a run (attribute ``case_bonds_<mode>``; NaN if absent)."""
    return float(ds.attrs.get(f"case_bonds_{mode}", np.nan))


def outlook_passages(path, mode, threshold):
    """(recorded threshold, window start, window length, first-passage t* per parent, NaN where
    none) of the unbreakable run ``path`` at its recorded threshold within :data:`THRESHOLD_RTOL`
    of ``threshold``; None where it has no such threshold. The solver records the first passage
    of every threshold and parent over the run's whole window (``first_passage_<mode>``), so a
    shorter window is a cut of these times."""
    with ncread.open_case(path) as ds:
        var = f"first_passage_{mode}"
        if var not in ds or not np.isfinite(threshold):
            return None
        thr = ds["threshold"].values.astype(float)
        i = int(np.argmin(np.abs(np.log(thr / threshold))))
        if abs(thr[i] / threshold - 1.0) > THRESHOLD_RTOL:
            return None
        start, length = ncread.window(ds)
        fp = ds[var].transpose("threshold", "agglomerate").values[i].astype(float)
    return float(thr[i]), start, length, fp


def outlook_columns(path, passages, durations, level=uncertainty.LEVEL):
    """The ``outlook_`` columns of the unbreakable run ``path`` from its ``passages``
    (:func:`outlook_passages`; None: NaN everywhere) cut to the common window (``durations``:
    ``survival.cut`` of them): threshold, own window length, parents, first passages k, exposure
    (time at risk), rate with its Poisson interval, and the passages in the first ``survival.EARLY``."""
    nan = float("nan")
    out = dict(outlook_case=ncread.name_of(path), outlook_threshold=nan, outlook_window_length=nan,
               outlook_parents=nan, outlook_crossed=nan, outlook_exposure=nan, outlook_rate=nan, outlook_lo=nan,
               outlook_hi=nan, outlook_early=nan)
    if passages is None:
        return out
    k, exposure, iv = first_event_rate(*durations, level=level)
    out.update(outlook_threshold=passages[0], outlook_window_length=passages[2], outlook_parents=len(passages[3]),
               outlook_crossed=k, outlook_exposure=exposure, outlook_rate=iv.value, outlook_lo=iv.lo,
               outlook_hi=iv.hi, outlook_early=survival.split(*durations)[0])
    return out


def outlook(path, mode, threshold, window=None, level=uncertainty.LEVEL):
    """First-passage outlook at ``threshold`` of the unbreakable run ``path``
    (:func:`outlook_columns`) over ``window`` from the end of its spin-up (its own window if None
    or longer): a first passage after it is censored at it."""
    passages = outlook_passages(path, mode, threshold)
    if passages is None:
        return outlook_columns(path, None, None)
    _, start, length, fp = passages
    w = length if window is None else min(window, length)
    return outlook_columns(path, passages, survival.cut(fp, start, w), level)


def equal_window(first, start, length, passages):
    """(W, (durations, observed) of the measured first failures, the same of the outlook's first
    passages or None without them): each run's times from the end of its spin-up (where the bonds
    become active), cut at W = the breakable run's window ``length``, or the reference's where
    shorter."""
    if passages is None:
        return length, survival.cut(first, start, length), None
    _, o_start, o_length, fp = passages
    w = min(length, o_length)
    return w, survival.cut(first, start, w), survival.cut(fp, o_start, w)


def case_times(path, mode, references):
    """(W, measured, outlook, the outlook's passages) of one breakable run (:func:`equal_window`),
    ``references`` as for :func:`case_row`."""
    with ncread.open_case(path) as ds:
        agg, phi, h = ncread.point_of(ds)
        start, length = ncread.window(ds)
        first = parent_failure_times(ds["bond_failure_t_star"].values, ds["contact_agglomerate"].values,
                                     n_parents(ds))
        strength = strength_of(ds, mode)
    ref = references.get(study.case_id(agg, phi, h))
    passages = outlook_passages(ref, mode, strength) if ref else None
    return (*equal_window(first, start, length, passages), passages)


def comparison(measured, outlook_times, window, level=uncertainty.LEVEL):
    """The measured first failures against the outlook's first passages, each (durations,
    observed) on the common ``window``: the Kaplan-Meier survival at its end with the band, the
    events in the first ``survival.EARLY``, the rate ratio with its exact interval, the p-values of
    the conditional binomial test (whole window, and after the first ``survival.EARLY``: the
    parents still at risk then, their later events) and of the log-rank test, and the verdicts."""
    row = dict(zip(("survival_end", "survival_end_lo", "survival_end_hi"),
                   survival.kaplan_meier(*measured, level=level).at(window)))
    row["failed_early"] = survival.split(*measured)[0]
    row.update({c: float("nan") for c in COMPARED}, rates_differ="untestable", rates_differ_after_early="untestable")
    if outlook_times is None:
        return row
    row.update(zip(("outlook_survival_end", "outlook_survival_end_lo", "outlook_survival_end_hi"),
                   survival.kaplan_meier(*outlook_times, level=level).at(window)))
    whole = survival.rate_test(np.sum(measured[1]), np.sum(measured[0]), np.sum(outlook_times[1]),
                               np.sum(outlook_times[0]), level)
    (_, k1, e1), (_, k2, e2) = survival.split(*measured), survival.split(*outlook_times)
    late = survival.rate_test(k1, e1, k2, e2, level)
    row.update(rate_over_outlook=whole.ratio, ratio_lo=whole.lo, ratio_hi=whole.hi, p_rate=whole.p_value,
               p_logrank=survival.logrank_p(measured, outlook_times), rates_differ=survival.differ(whole.p_value, level),
               p_rate_after_early=late.p_value, rates_differ_after_early=survival.differ(late.p_value, level))
    return row


def case_row(path, mode, references):
    """One row of the table (``COLUMNS``); ``references`` maps a point's ``study.case_id`` to the
    unbreakable run of that point."""
    with ncread.open_case(path) as ds:
        missing = [v for v in ("bond_failure_t_star", "bond_failure_mode", "bond_intact", "fragment_count",
                               "contact_agglomerate") if v not in ds]
        if missing:
            raise ValueError(f"{path}: no {', '.join(missing)}: not a run with finite bond strengths")
        agg, phi, h = ncread.point_of(ds)
        case = provenance.resolved_case(ds, path)
        start, length = ncread.window(ds)
        _, intact = intact_curve(ds)
        frag = fragments_end(ds)
        fails = failures_by_mode(ds)
        strength = strength_of(ds, mode)
        n = n_parents(ds)
        overlap = float(ds["max_overlap_over_a"].max()) if "max_overlap_over_a" in ds else np.nan
        commit = str(ds.attrs.get("code_commit", "unknown"))
    ref = references.get(study.case_id(agg, phi, h))
    ref_commit = ""
    if ref:  # the two runs must start alike: the same resolved settings but the bonds and the window
        with ncread.open_case(ref) as rds:
            provenance.check_same(case, path, provenance.resolved_case(rds, ref), ref, allowed=REFERENCE_AXES,
                                  what="a breakable run and its unbreakable reference")
            ref_commit = str(rds.attrs.get("code_commit", "unknown"))
    w, measured, out_times, passages = case_times(path, mode, references)
    k, exposure, iv = first_event_rate(*measured)
    row = dict(case=ncread.name_of(path), agglomerate=agg, phi=phi, h_over_H=h, mode=mode, strength=strength,
               parents=n, window_start=start, window_length=length, common_window=w, failed_parents=k,
               exposure=exposure, rate=iv.value, rate_lo=iv.lo, rate_hi=iv.hi)
    row.update(outlook_columns(ref, passages, out_times) if ref else
               {c: np.nan for c in COLUMNS if c.startswith("outlook_")})
    row.update(comparison(measured, out_times, w))
    row["intact_fraction_end"] = float(intact[-1]) if len(intact) else np.nan
    row.update({f"fragments_{s}": c for s, c in frag.items()})
    row.update({f"failures_{m}": c for m, c in fails.items()})
    row["failures"] = sum(fails.values())
    row["max_overlap_over_a"] = overlap
    row.update(code_commit=commit, reference_commit=ref_commit, _case=case)
    return row


def table(paths, mode, references):
    rows = [case_row(p, mode, references) for p in paths]
    df = pd.DataFrame(rows, columns=COLUMNS + ["_case"])  # _case: the resolved case, not written
    return df.sort_values(["agglomerate", "h_over_H", "strength"], ascending=[False, True, True], ignore_index=True)


#: the settings of the runs named in the report, in this order (dotted keys of the resolved case)
PROFILE_KEYS = ("resolution.a", "resolution.steps_per_shear_time", "precision", "ibm.n_iter", "initial_flow",
                "time.spinup", "time.stats", "sampling.every", "interactions.prefactor", "mach_cap", "seed")


def provenance_line(df):
    """What made the runs: the commits of the breakable runs and of their references, and the
    settings all breakable runs share (their resolved cases, ``case_yaml``; a key whose values
    differ lists them)."""
    if not len(df):
        return "No runs."
    shared = provenance.profile_of(list(df._case), axes=("bonds", "agglomerate", "phi", "h_over_H"))
    settings = ", ".join(f"`{k}` {' or '.join(v) if isinstance(v, list) else v}"
                         for k, v in ((k, shared[k]) for k in PROFILE_KEYS if k in shared))
    refs = sorted({c for c in df.reference_commit if c})
    return (f"Runs: {len(df)} breakable runs made by commit(s) {', '.join(sorted(set(df.code_commit)))}; their "
            f"unbreakable references by {', '.join(refs) or 'none'}. Settings shared by every breakable run (their "
            f"resolved cases, `case_yaml`): {settings or 'none named'}.")


# -- figures ---------------------------------------------------------------------------------------
def point_label(agg, phi, h):
    return f"{agg} phi={phi:g} h/H={h:g}"


def _points(df):
    return list(dict.fromkeys(zip(df.agglomerate, df.phi, df.h_over_H)))


def _panels(n):
    fig, axes = plt.subplots(1, max(n, 1), figsize=(3.4 * max(n, 1), 3.0), squeeze=False)
    return fig, axes[0]


def _by_point(df, paths):
    """{point: [(strength, path), ...]} in the table's order."""
    by_name = {ncread.name_of(p): p for p in paths}
    out = {}
    for r in df.itertuples():
        out.setdefault((r.agglomerate, r.phi, r.h_over_H), []).append((r.strength, by_name[r.case]))
    return out


def figure_intact(df, paths, stem):
    points = _by_point(df, paths)
    fig, axes = _panels(len(points))
    for ax, (point, runs) in zip(axes, points.items()):
        for strength, path in runs:
            with ncread.open_case(path) as ds:
                t, frac = intact_curve(ds)
                start, _ = ncread.window(ds)
            ax.plot(t, frac, lw=1.0, drawstyle="steps-post", label=f"strength {strength:g}")
        ax.axvline(start, color="0.6", lw=0.6, ls=":")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(point_label(*point), fontsize=8)
        ax.set_xlabel(r"$t^* = t\dot\gamma_w$")
        ax.legend(fontsize=6)
    axes[0].set_ylabel("fraction of intact parents")
    _save(fig, stem)


def _step(km, window):
    """(t, S, lo, hi) of a :class:`survival.Survival` drawn as steps up to ``window``."""
    return (np.append(km.t, window), np.append(km.s, km.s[-1]), np.append(km.lo, km.lo[-1]),
            np.append(km.hi, km.hi[-1]))


def figure_survival(df, paths, references, stem):
    """Per case, the Kaplan-Meier curves of the measured first failures and of the outlook's first
    passages on the common window, with their 95 % bands; the first ``survival.EARLY`` shaded."""
    by_name = {ncread.name_of(p): p for p in paths}
    points = {}
    for r in df.itertuples():
        points.setdefault((r.agglomerate, r.phi, r.h_over_H), []).append(r)
    ncol = max((len(v) for v in points.values()), default=1)
    fig, axes = plt.subplots(max(len(points), 1), ncol, figsize=(3.2 * ncol, 2.5 * max(len(points), 1)),
                             squeeze=False, sharey=True)
    for i, (point, rows) in enumerate(points.items()):
        for j, r in enumerate(rows):
            ax = axes[i, j]
            w, measured, out, _ = case_times(by_name[r.case], r.mode, references)
            ax.axvspan(0.0, min(survival.EARLY, w), color="0.92", lw=0)
            for times, colour, label in ((measured, "C0", "first failure"), (out, "C3", "outlook first passage")):
                if times is None:
                    continue
                t, s, lo, hi = _step(survival.kaplan_meier(*times), w)
                ax.step(t, s, where="post", color=colour, lw=1.0, label=label)
                ax.fill_between(t, lo, hi, step="post", color=colour, alpha=0.2, lw=0)
            ax.set_xlim(0.0, w)
            ax.set_ylim(-0.02, 1.02)
            ax.set_title(f"{point_label(*point)}\nstrength {r.strength:g}: p = {r.p_rate:.2g}, "
                         f"log-rank {r.p_logrank:.2g}", fontsize=7)
            if i == len(points) - 1:
                ax.set_xlabel(r"$t^*$ since the bonds became active")
            if j == 0:
                ax.set_ylabel("parents without event")
            if i == 0 and j == 0:
                ax.legend(fontsize=6, loc="lower left")
        for j in range(len(rows), ncol):
            axes[i, j].axis("off")
    _save(fig, stem)


def figure_fragments(df, stem):
    points = _points(df)
    fig, axes = _panels(len(points))
    sizes = np.array(FRAGMENT_SIZES, dtype=float)
    for ax, point in zip(axes, points):
        g = df[(df.agglomerate == point[0]) & (df.phi == point[1]) & (df.h_over_H == point[2])]
        width = 0.8 / max(len(g), 1)
        for j, r in enumerate(g.itertuples()):
            counts = [getattr(r, f"fragments_{s}") for s in FRAGMENT_SIZES]
            ax.bar(sizes - 0.4 + (j + 0.5) * width, counts, width, label=f"strength {r.strength:g}")
        ax.set_xticks(sizes)
        ax.set_title(point_label(*point), fontsize=8)
        ax.set_xlabel("bodies of this many spheres")
        ax.legend(fontsize=6)
    axes[0].set_ylabel("number of bodies at the end")
    _save(fig, stem)


def ridge_outline(ds):
    """Rectangles (x0, x1, z0, z1) of the ridge in lattice units, as ``solver/lbm/geometry.channel``
    places it: w = round(w/L L) nodes wide from x0 = (L - w) // 2 (centred in x), h = round(h/H H)
    nodes high on the bottom wall z = 0 (and on the top wall when symmetric); none in the uniform
    channel. L, H, the ridge's h and w from the attributes where written, else from the grid."""
    a = ds.attrs
    L = int(a.get("L", ds.sizes.get("x", 0)))
    H = int(a.get("H", ds.sizes.get("z", 0)))
    h = int(a.get("ridge_h", round(float(a.get("case_h_over_H", 0.0)) * H)))
    w = int(a.get("ridge_w", round(float(a.get("case_w_over_L", W_OVER_L)) * L)))
    if h < 1 or w < 1:
        return []
    x0 = (L - w) // 2
    out = [(x0, x0 + w, 0, h)]
    if str(a.get("contraction", a.get("case_contraction", "one-sided"))) == "symmetric":
        out.append((x0, x0 + w, H - h, H))
    return out


def figure_positions(df, paths, stem):
    points = _by_point(df, paths)
    fig, axes = _panels(len(points))
    markers = {1: "o", 2: "s", 3: "^", 4: "D"}
    for ax, (point, runs) in zip(axes, points.items()):
        L = H = None
        for j, (strength, path) in enumerate(runs):
            with ncread.open_case(path) as ds:
                pos = ds["bond_failure_position"].transpose("contact", "vec").values.astype(float)
                mode = ds["bond_failure_mode"].values.astype(int)
                L = int(ds.attrs.get("L", ds.sizes.get("x", 0)))
                H = int(ds.attrs.get("H", ds.sizes.get("z", 0)))
                ridges = ridge_outline(ds)
            for code, name in FAILURE_MODES.items():
                sel = (mode == code) & np.isfinite(pos[:, 0])
                if sel.any():
                    ax.scatter(pos[sel, 0], pos[sel, 2], s=9, marker=markers[code], color=f"C{j}",
                               label=f"{strength:g} {name}")
        for x0, x1, z0, z1 in ridges:
            ax.add_patch(plt.Rectangle((x0, z0), x1 - x0, z1 - z0, fill=False, hatch="//", ec="0.3", lw=0.8))
        if L and H:
            ax.set_xlim(0, L)
            ax.set_ylim(0, H)
            ax.set_aspect("equal")
        ax.set_title(point_label(*point), fontsize=8)
        ax.set_xlabel("x (lattice units)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=5, loc="upper right")
    axes[0].set_ylabel("z (lattice units)")
    _save(fig, stem)


def _save(fig, stem):
    fig.tight_layout()
    fig.savefig(stem, dpi=130)
    plt.close(fig)


# -- report ---------------------------------------------------------------------------------------
def _ci(v, lo, hi):
    return "" if np.isnan(v) else f"{v:.3g} [{lo:.3g}, {hi:.3g}]"


def _p(v):
    return "" if not np.isfinite(v) else f"{v:.2g}"


def _verdicts(df, column, p_column):
    """A sentence counting the verdicts of ``column`` (``survival.differ``)."""
    yes = df[df[column] == "yes"]
    testable = int((df[column] != "untestable").sum())
    return (f"{len(yes)} of {testable} testable cases" + (" (" + ", ".join(
        f"{r.case}: p = {_p(getattr(r, p_column))}" for r in yes.itertuples()) + ")" if len(yes) else "")
        + f"; {len(df) - testable} untestable (no event in either run, or no parent at risk in one)")


def method_lines(early):
    """The section "What is compared" of the report."""
    return [
        "## What is compared", "",
        "- **equal windows**: in both runs a parent's time is measured from the end of the spin-up, when the "
        "bonds become active, and cut at the same length W (`common_window`: the breakable run's window, or "
        "the reference's if shorter). The outlook's first passages are recorded over the unbreakable run's "
        "own, longer window; a passage later than W after its start is censored at W, as a parent still "
        "intact at the end of the breakable run.",
        "- **measured**: per parent agglomerate, the time to its first bond failure. It includes whatever "
        "made the bond fail in the breakable run: the loads on a parent before its first failure, and "
        "also the flow, collisions and wakes of the fragments of other parents, which the unbreakable "
        "run does not have. The later failures of a parent (its fragments' own bonds, cascades) do not "
        "enter; they are in the fragment counts and the failures by mode.",
        "- **outlook**: per parent, the time to the first passage of the same threshold |F_n*| = strength by "
        "any of its contacts in the default study's unbreakable run of the same point (`first_passage_<mode>`; "
        "`docs/results-default.md`, rule `breakage_outlook`), in agglomerates that never break.",
        "- **survival curves**: both as Kaplan-Meier curves (the fraction of parents without their first event) "
        "with pointwise 95 % bands (Greenwood's variance on the log(-log S) scale; `scipy.stats.ecdf`), "
        "`docs/figures/breakage/survival.png`; S at W with its band in the CSV (`survival_end`, "
        "`outlook_survival_end`).",
        "- **rates**: first events per parent per 1/gamma_w = events over the time the parents were at risk "
        "(each parent fails once at most: its first failure), with Garwood's exact 95 % Poisson intervals "
        "(`solver.stats.uncertainty.poisson_rate_interval`).",
        "- **the test**: the two rates are compared by the exact conditional test of two Poisson rates: given "
        "the n1 + n2 events, n1 ~ Binomial(n1 + n2, E1 / (E1 + E2)) if the rates are equal (`scipy.stats."
        "binomtest`, two-sided); the rate ratio's interval is the exact conditional one (Clopper-Pearson, "
        "mapped to the ratio). The verdict `rates differ` is yes where p < 0.05, unresolved where not (no "
        "difference resolved; not a proof of equal rates), untestable without any event. The log-rank p "
        "(`scipy.stats.logrank`) compares the two curves without assuming a constant rate. The two runs "
        "share their seed and start, so until its first failure a parent follows the same path in both: "
        "the two counts are positively correlated, and the test, which takes them as independent, errs on "
        "the side of finding no difference.",
        f"- **the first {early:g}/gamma_w** after the bonds become active is the start-up transient (loads "
        "that built up while the bonds could not fail): its failures (`early`) and first passages "
        "(`outlook early`) are counted apart, and the test is repeated without them (`p after`: the parents "
        f"still at risk at {early:g}/gamma_w, their later events over their later time at risk).",
        ""]


def _overlap_line(overlap):
    """The largest overlap of all cases against the seed's bound (or that the runs do not record it)."""
    if not np.isfinite(overlap).any():
        return "The runs do not record the sphere overlap."
    worst = float(np.nanmax(overlap))
    return (f"Largest sphere overlap of any case: {worst:.2g} a ({'within' if worst < OVERLAP_BOUND else 'above'} "
            f"the seed's bound of {OVERLAP_BOUND:g} a for collisions).")


def markdown(df, config, figures, doc_dir="docs"):
    mode = config.get("mode", "tensile")
    early = survival.EARLY
    lines = ["# Breakage with finite-strength bonds", "",
             "Generated by `snakemake --cores 2 breakage` (`workflow/scripts/breakage_study.py`) from "
             "`config/breakage.yaml`; do not edit by hand. Every case runs one point of the default study with "
             f"one finite {mode} bond strength (units mu gamma_w a^2, those of F_n*; the other strengths "
             "unbreakable), bonds active from the end of the spin-up, on the default study's profile with "
             f"{config['profile']['time']['stats']:g}/gamma_w of statistics.", "",
             provenance_line(df), ""] + method_lines(early)
    show = pd.DataFrame({
        "case": df.case, "strength": df.strength, "W": df.common_window, "parents": df.parents,
        "failed": df.failed_parents, "early": df.failed_early,
        "rate [95 %]": [_ci(r.rate, r.rate_lo, r.rate_hi) for r in df.itertuples()],
        "passed": df.outlook_crossed, "outlook early": df.outlook_early,
        "outlook [95 %]": [_ci(r.outlook_rate, r.outlook_lo, r.outlook_hi) for r in df.itertuples()],
        "rate / outlook [95 %]": [_ci(r.rate_over_outlook, r.ratio_lo, r.ratio_hi) for r in df.itertuples()],
        "p": [_p(v) for v in df.p_rate], "p log-rank": [_p(v) for v in df.p_logrank],
        "rates differ": df.rates_differ, "p after": [_p(v) for v in df.p_rate_after_early],
        "intact at end": df.intact_fraction_end,
        **{f"bodies of {s}": df[f"fragments_{s}"] for s in FRAGMENT_SIZES},
        **{f"fail {m}": df[f"failures_{m}"] for m in FAILURE_MODES.values()},
        "overlap / a": df.max_overlap_over_a,
    })
    lines += ["## Every case", "", ncread.markdown(show), "",
              "Rates per parent per 1/gamma_w over the common window W; `failed`, `passed`: parents with their "
              f"first failure, first passage in W; `early`: of those, in the first {early:g}/gamma_w; `p`: the "
              "conditional binomial test of equal rates, `p after`: the same after the first "
              f"{early:g}/gamma_w; `bodies of s`: rigid bodies of s spheres at the end; `fail`: failed bonds by "
              "mode; `overlap / a`: the largest sphere overlap of the run (the pairs of failed bonds included). Every column, the exposures, the survival at W and the outlook's threshold and own window: "
              "`docs/data/breakage.csv`.", ""]
    if len(df):
        lines += [f"The measured rate differs from the outlook (p < 0.05) in {_verdicts(df, 'rates_differ', 'p_rate')}"
                  ". Leaving out the first "
                  f"{early:g}/gamma_w: {_verdicts(df, 'rates_differ_after_early', 'p_rate_after_early')}.", "",
                  f"In the first {early:g}/gamma_w after the bonds became active {int(df.failed_early.sum())} of the "
                  f"{int(df.failed_parents.sum())} first failures of all cases happened, and "
                  f"{int(np.nansum(df.outlook_early))} of the outlook's {int(np.nansum(df.outlook_crossed))} "
                  "first passages, loaded by the start-up transient rather than the steady flow.", "",
                  _overlap_line(df.max_overlap_over_a), ""]
    lines += ["## Figures", ""] + [f"![{t}]({os.path.relpath(p, doc_dir)})" for t, p in figures] + [""]
    return "\n".join(lines)


def sensitivity_lines(csv):
    """The sensitivity table of ``scripts/breakage_sensitivity.py`` (its CSV), if it exists."""
    if not csv or not os.path.exists(csv):
        return []
    s = pd.read_csv(csv)
    show = pd.DataFrame({
        "case": s.case, "variant": s.variant, "failed": [f"{r.failed_parents} of {r.parents}" for r in s.itertuples()],
        "rate [95 %]": [_ci(r.rate, r.rate_lo, r.rate_hi) for r in s.itertuples()],
        "ratio to base [95 %]": [_ci(r.ratio_to_base, r.ratio_lo, r.ratio_hi) for r in s.itertuples()],
        "p (equal rate)": [_p(v) for v in s.p_equal_rate], "bond failures": s.bond_failures,
        "overlap / a": s.max_overlap_over_a, "peak Mach": s.peak_mach})
    return ["## Sensitivity to the contact model", "",
            "Two cases of this study rerun with each free parameter of the contact model varied "
            "(`scripts/breakage_sensitivity.py`, which says what and how; `docs/data/breakage-sensitivity.csv`; "
            f"runs at commit {', '.join(sorted(set(map(str, s.code_commit))))}): the soft-sphere stiffness "
            "and its switch-on distances halved and doubled, the lubrication's saturation gap x0.1 and x10. "
            "Rates per parent per 1/gamma_w over the case's window; the ratio to the base run of the case and "
            "the conditional binomial test of equal rates (the same test as above).", "",
            ncread.markdown(show), ""]


def main(runs, references, out, config, sensitivity=None):
    mode = config.get("mode", "tensile")
    refs = {ncread.name_of(p): p for p in references}
    df = table(runs, mode, refs)
    for key in ("intact", "survival", "fragments", "positions", "csv", "doc"):
        os.makedirs(os.path.dirname(out[key]) or ".", exist_ok=True)
    figure_intact(df, runs, out["intact"])
    figure_survival(df, runs, refs, out["survival"])
    figure_fragments(df, out["fragments"])
    figure_positions(df, runs, out["positions"])
    df.to_csv(out["csv"], columns=COLUMNS, index=False, float_format="%.6g")
    with open(out["doc"], "w") as fh:
        fh.write(markdown(df, config, [("intact parents against t*", out["intact"]),
                                       ("survival of the parents: measured first failures and outlook first "
                                        "passages on the common window", out["survival"]),
                                       ("fragment sizes at the end", out["fragments"]),
                                       ("positions of the bond failures", out["positions"])],
                          os.path.dirname(out["doc"]) or "."))
        extra = sensitivity_lines(sensitivity)
        if extra:
            fh.write("\n" + "\n".join(extra))
    return df


smk = globals().get("snakemake")  # set when Snakemake runs this as a script
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main(list(smk.input.runs), list(smk.input.references), dict(smk.output.items()), smk.params.config,
         smk.params.sensitivity)
