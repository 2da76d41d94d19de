"""The breakage study with finite-strength bonds (target ``breakage``, ``config/breakage.yaml``):
counting only, from the netCDF of each case and of the default study's unbreakable run of the same
point. Per case:

- the measured breakage rate per parent per 1/gamma_w: the parents whose first bond failed in the
  statistics window (``bond_failure_t_star`` of their bonds, ``contact_agglomerate``) over the time
  the parents stayed intact within the window (each from the window's start to its first failure,
  or the whole window), with Garwood's exact 95 % Poisson interval
  (``solver.stats.uncertainty.poisson_rate_interval``);
- beside it the first-passage outlook at the same threshold (= the strength) from the unbreakable
  run (``breakage.rates`` on ``first_passage_<mode>``), with its own Poisson interval;
- the resolved settings of the two runs (``case_yaml``) checked alike but for the bonds and the
  window (:data:`REFERENCE_AXES`), else refused naming both files;
- the fraction of intact parents at the end, the fragment-size counts at the end
  (``fragment_count``) and the failures by mode (``bond_failure_mode``).

Writes ``docs/breakage.md``, ``docs/data/breakage.csv`` and three figures (intact parents against
t*, fragment sizes at the end, x-z positions of the failures with the ridge outline)."""
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import breakage  # noqa: E402  (the outlook's rates)
import ncread  # noqa: E402
import provenance  # noqa: E402
import study  # noqa: E402
from solver.stats import uncertainty  # noqa: E402

#: ``bond_failure_mode`` values (0: intact)
FAILURE_MODES = {1: "tensile", 2: "compressive", 3: "tangential", 4: "moment"}
FRAGMENT_SIZES = (1, 2, 3, 4)
#: the strength and the outlook's threshold are the same when within this relative distance
THRESHOLD_RTOL = 5e-3
#: where a breakable run and its unbreakable reference may differ: the bonds, and the window
#: (the reference's is the study's; the rates are per time at risk)
REFERENCE_AXES = ("bonds", "time.stats", "sampling.snapshots")
#: the default w/L of the ridge (solver/data/case.schema.yaml), used if the file does not say
W_OVER_L = 0.1

COLUMNS = (["case", "agglomerate", "phi", "h_over_H", "mode", "strength", "parents", "window_start",
            "window_length", "failed_parents", "exposure", "rate", "rate_lo", "rate_hi",
            "outlook_case", "outlook_threshold", "outlook_window_length", "outlook_crossed", "outlook_exposure",
            "outlook_rate", "outlook_lo", "outlook_hi", "rate_over_outlook", "intact_fraction_end"]
           + [f"fragments_{s}" for s in FRAGMENT_SIZES]
           + [f"failures_{m}" for m in FAILURE_MODES.values()] + ["failures"])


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


def measured_rate(first_failure, start, length, level=uncertainty.LEVEL):
    """(failed parents k, exposure, Interval of k / exposure): a parent is exposed from ``start``
    until its first failure, or for the whole window ``length`` if it stayed intact in it."""
    t = np.asarray(first_failure, dtype=float)
    failed = np.isfinite(t) & (t <= start + length * (1 + 1e-12))
    exposure = float(np.where(failed, np.clip(t - start, 0.0, length), length).sum())
    k = int(failed.sum())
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


def outlook(path, mode, threshold, level=uncertainty.LEVEL):
    """First-passage outlook at ``threshold`` of the unbreakable run ``path``: dict with the
    recorded threshold used (the one within :data:`THRESHOLD_RTOL` of ``threshold``; else NaN
    everywhere), the window length, first passages k, exposure (time at risk, as
    ``breakage.rates``), rate and its Poisson interval."""
    nan = float("nan")
    out = dict(outlook_case=ncread.name_of(path), outlook_threshold=nan, outlook_window_length=nan,
               outlook_crossed=nan, outlook_exposure=nan, outlook_rate=nan, outlook_lo=nan, outlook_hi=nan)
    with ncread.open_case(path) as ds:
        var = f"first_passage_{mode}"
        if var not in ds or not np.isfinite(threshold):
            return out
        thr = ds["threshold"].values.astype(float)
        i = int(np.argmin(np.abs(np.log(thr / threshold))))
        if abs(thr[i] / threshold - 1.0) > THRESHOLD_RTOL:
            return out
        start, length = ncread.window(ds)
        fp = ds[var].transpose("threshold", "agglomerate").values[i:i + 1].astype(float)
    _, rate = breakage.rates(fp, start, length)
    crossed = np.isfinite(fp[0])
    k = int(crossed.sum())
    exposure = float(np.where(crossed, np.clip(fp[0] - start, 0.0, length), length).sum())
    iv = uncertainty.poisson_rate_interval(k, exposure, level)
    out.update(outlook_threshold=float(thr[i]), outlook_window_length=length, outlook_crossed=k,
               outlook_exposure=exposure, outlook_rate=float(rate[0]), outlook_lo=iv.lo, outlook_hi=iv.hi)
    return out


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
        n = n_parents(ds)
        first = parent_failure_times(ds["bond_failure_t_star"].values, ds["contact_agglomerate"].values, n)
        k, exposure, iv = measured_rate(first, start, length)
        _, intact = intact_curve(ds)
        frag = fragments_end(ds)
        fails = failures_by_mode(ds)
        strength = strength_of(ds, mode)
    row = dict(case=ncread.name_of(path), agglomerate=agg, phi=phi, h_over_H=h, mode=mode, strength=strength,
               parents=n, window_start=start, window_length=length, failed_parents=k, exposure=exposure,
               rate=iv.value, rate_lo=iv.lo, rate_hi=iv.hi)
    ref = references.get(study.case_id(agg, phi, h))
    if ref:  # the two runs must start alike: the same resolved settings but the bonds and the window
        with ncread.open_case(ref) as rds:
            provenance.check_same(case, path, provenance.resolved_case(rds, ref), ref, allowed=REFERENCE_AXES,
                                  what="a breakable run and its unbreakable reference")
    row.update(outlook(ref, mode, strength) if ref else
               {c: np.nan for c in COLUMNS if c.startswith("outlook_")})
    out_rate = row["outlook_rate"]
    row["rate_over_outlook"] = iv.value / out_rate if np.isfinite(out_rate) and out_rate > 0 else np.nan
    row["intact_fraction_end"] = float(intact[-1]) if len(intact) else np.nan
    row.update({f"fragments_{s}": c for s, c in frag.items()})
    row.update({f"failures_{m}": c for m, c in fails.items()})
    row["failures"] = sum(fails.values())
    return row


def table(paths, mode, references):
    rows = [case_row(p, mode, references) for p in paths]
    df = pd.DataFrame(rows, columns=COLUMNS)
    return df.sort_values(["agglomerate", "h_over_H", "strength"], ascending=[False, True, True], ignore_index=True)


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
    return "" if not np.isfinite(v) else f"{v:.3g} [{lo:.3g}, {hi:.3g}]"


def markdown(df, config, figures, doc_dir="docs"):
    mode = config.get("mode", "tensile")
    lines = ["# Breakage with finite-strength bonds", "",
             "Generated by `snakemake --cores 2 breakage` (`workflow/scripts/breakage_study.py`) from "
             "`config/breakage.yaml`; do not edit by hand. Every case runs one point of the default study with "
             f"one finite {mode} bond strength (units mu gamma_w a^2, those of F_n*; the other strengths "
             "unbreakable), bonds active from the end of the spin-up, on the default study's profile with "
             f"{config['profile']['time']['stats']:g}/gamma_w of statistics.", "",
             "## What is compared", "",
             "- **measured rate**: per parent agglomerate per 1/gamma_w, the parents whose first bond failed in "
             "the statistics window over the time the parents stayed intact within it. It includes whatever "
             "made the bond fail in the breakable run: the loads on a parent before its first failure, and "
             "also the flow, collisions and wakes of the fragments of other parents, which the unbreakable "
             "run does not have. The later failures of a parent (its fragments' own bonds, cascades) do not "
             "enter the rate; they are in the fragment counts and the failures by mode.",
             "- **outlook**: the first-passage rate of the same threshold |F_n*| = strength in the default "
             "study's unbreakable run of the same point (`docs/results-default.md`, rule `breakage_outlook`): "
             "the first time any contact of a parent reached it, in agglomerates that never break, over its "
             "own window.",
             "- Both are Poisson counts over an exposure (parents x time at risk); the intervals are Garwood's "
             "exact 95 % intervals (`solver.stats.uncertainty.poisson_rate_interval`). The two runs start alike "
             "(same seed and profile): until a first bond fails the breakable run should follow the unbreakable "
             "one, so a ratio far from 1 says how much the fragments change the loads of the parents still "
             "intact, beyond the sampling noise of the two counts.",
             ""]
    show = pd.DataFrame({
        "case": df.case, "strength": df.strength, "parents": df.parents, "failed": df.failed_parents,
        "rate [95 %]": [_ci(r.rate, r.rate_lo, r.rate_hi) for r in df.itertuples()],
        "outlook [95 %]": [_ci(r.outlook_rate, r.outlook_lo, r.outlook_hi) for r in df.itertuples()],
        "rate / outlook": df.rate_over_outlook,
        "intact at end": df.intact_fraction_end,
        **{f"bodies of {s}": df[f"fragments_{s}"] for s in FRAGMENT_SIZES},
        **{f"fail {m}": df[f"failures_{m}"] for m in FAILURE_MODES.values()},
    })
    lines += ["## Every case", "", ncread.markdown(show), "",
              "Rates per parent per 1/gamma_w; `bodies of s`: rigid bodies of s spheres at the end; `fail`: "
              "failed bonds by mode. Every column, the exposures and the outlook's threshold and window: "
              "`docs/data/breakage.csv`.", ""]
    both = df[np.isfinite(df.rate_lo) & np.isfinite(df.outlook_lo)]
    if len(both):
        apart = both[(both.rate_lo > both.outlook_hi) | (both.rate_hi < both.outlook_lo)]
        lines += [f"In {len(apart)} of {len(both)} cases the intervals of the measured rate and the outlook do not "
                  "overlap" + (": " + ", ".join(apart.case) if len(apart) else "") + ".", ""]
    lines += ["## Figures", ""] + [f"![{t}]({os.path.relpath(p, doc_dir)})" for t, p in figures] + [""]
    return "\n".join(lines)


def main(runs, references, out, config):
    mode = config.get("mode", "tensile")
    refs = {ncread.name_of(p): p for p in references}
    df = table(runs, mode, refs)
    for key in ("intact", "fragments", "positions", "csv", "doc"):
        os.makedirs(os.path.dirname(out[key]) or ".", exist_ok=True)
    figure_intact(df, runs, out["intact"])
    figure_fragments(df, out["fragments"])
    figure_positions(df, runs, out["positions"])
    df.to_csv(out["csv"], index=False, float_format="%.6g")
    with open(out["doc"], "w") as fh:
        fh.write(markdown(df, config, [("intact parents against t*", out["intact"]),
                                       ("fragment sizes at the end", out["fragments"]),
                                       ("positions of the bond failures", out["positions"])],
                          os.path.dirname(out["doc"]) or "."))
    return df


smk = globals().get("snakemake")  # set when Snakemake runs this as a script
if smk is not None:
    sys.stderr = open(smk.log[0], "w")
    main(list(smk.input.runs), list(smk.input.references), dict(smk.output.items()), smk.params.config)
