"""Reading a case's netCDF (the contract in docs: attributes, pooled F_n* statistics, histogram,
first passages). Shared by the table, breakage and figure scripts; no physics here."""
import os

import numpy as np
import xarray as xr
from solver.stats import contact_statistics as statistics
from solver.stats.contact_statistics import histogram_percentiles as percentiles  # noqa: F401  (used by the scripts)
from solver.stats import uncertainty


def name_of(path):
    """Case id of a result file ``results/runs/<id>.nc``."""
    return os.path.basename(str(path)).removesuffix(".nc")


def open_case(path):
    return xr.open_dataset(path)


def has_contacts(ds):
    return "Fn_star_counts" in ds and ds.sizes.get("contact", 0) > 0


def histogram(ds):
    """(bin centres, bin edges, counts as float) of the pooled F_n* histogram."""
    return (ds["Fn_star_bin"].values.astype(float), ds["Fn_star_bin_edges"].values.astype(float),
            ds["Fn_star_counts"].values.astype(float))


def pdf(ds):
    """(bin centres, probability density): counts over (total count x bin width)."""
    centres, edges, counts = histogram(ds)
    total = counts.sum()
    dens = counts / (total * np.diff(edges)) if total > 0 else np.zeros_like(counts)
    return centres, dens


def pooled_moments(ds):
    """(count, mean, std, min, max) of F_n* from the pooled scalars."""
    n = float(ds["Fn_star_pooled_count"])
    if n <= 0:
        return 0, float("nan"), float("nan"), float("nan"), float("nan")
    s, s2 = float(ds["Fn_star_pooled_sum"]), float(ds["Fn_star_pooled_sum_sq"])
    mean = s / n
    var = max(s2 / n - mean * mean, 0.0)
    return int(n), mean, float(np.sqrt(var)), float(ds["Fn_star_pooled_min"]), float(ds["Fn_star_pooled_max"])


def tail_fit(centres, dens, start, side, centre):
    """Fit the log-PDF of one tail (F >= start for side "high", F <= start for "low"):
    Gaussian  log p = c0 - (F - m)^2 / (2 s^2)  against  exponential  log p = c0 - |F - m| / lam,
    with m = ``centre`` (the pooled mean), both linear least squares in two coefficients.
    Returns (better, coefficient, rms_gauss, rms_exp): better is "gaussian" (coefficient s) or
    "exponential" (coefficient lam), or "undetermined" with fewer than 3 non-empty bins."""
    sel = (centres >= start) if side == "high" else (centres <= start)
    sel &= dens > 0
    if sel.sum() < 3:
        return "undetermined", float("nan"), float("nan"), float("nan")
    d = np.abs(centres[sel] - centre)
    y = np.log(dens[sel])
    fits = {}
    for kind, x in (("gaussian", d * d), ("exponential", d)):
        A = np.column_stack([np.ones_like(x), x])
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
        rms = float(np.sqrt(np.mean((A @ coef - y) ** 2)))
        slope = coef[1]
        if slope >= 0:
            scale = float("inf")
        elif kind == "gaussian":
            scale = float(np.sqrt(-1.0 / (2.0 * slope)))
        else:
            scale = float(-1.0 / slope)
        fits[kind] = (rms, scale)
    better = "gaussian" if fits["gaussian"][0] <= fits["exponential"][0] else "exponential"
    return better, fits[better][1], fits["gaussian"][0], fits["exponential"][0]


def has_blocks(ds):
    return "Fn_star_block_counts" in ds and ds.sizes.get("block", 0) > 0


def block_parts(ds):
    """Per-block sufficient sums of the F_n* statistics (``solver.stats.contact_statistics.block_parts``), the
    blocks that hold steps only; None for a file without time blocks."""
    if not has_blocks(ds):
        return None
    parts = statistics.block_parts(*(ds[v].values for v in (
        "Fn_star_block_counts", "Fn_star_block_count", "Fn_star_block_sum", "Fn_star_block_sum_sq",
        "collisions_block", "block_steps")))
    return parts[ds["block_steps"].values > 0]


def _sides_per_block(ds, stem, dim):
    """(n_blocks, 2, n) of the variables ``<stem>_tensile`` and ``<stem>_compressive`` (block, dim),
    the blocks that hold steps only; None for a file without them."""
    if not has_blocks(ds) or f"{stem}_tensile" not in ds:
        return None
    v = np.stack([ds[f"{stem}_{s}"].transpose("block", dim).values for s in ("tensile", "compressive")], axis=1)
    return v[ds["block_steps"].values > 0]


def episodes(ds):
    """(n_blocks, 2, n_x) exceedance episodes per time block, side (tensile, compressive) and
    threshold ``episode_threshold``; None for a file without them."""
    return _sides_per_block(ds, "episodes_block", "episode_threshold")


def block_agg_max(ds):
    """(n_blocks, 2, n_agg) block maxima of F_n* and -F_n* per time block and agglomerate; None for
    a file without them."""
    return _sides_per_block(ds, "Fn_star_block_agg_max", "agglomerate")


def block_length(ds):
    """Length of the time blocks, 1/gamma_w (NaN without blocks)."""
    if not has_blocks(ds):
        return float("nan")
    return float(ds.attrs.get("case_statistics_block", np.nan))


def samples_integral_time(ds):
    """Integral time of F_n* (1/gamma_w) from the samples of every contact after the spin-up
    (``solver.stats.contact_statistics.samples_integral_time``); NaN with fewer than 4 samples."""
    if "Fn_star" not in ds or ds.sizes.get("contact", 0) == 0:
        return float("nan")
    start, _ = window(ds)
    t = ds["t_star"].values
    keep = t > start + 1e-9
    if keep.sum() < 4:
        return float("nan")
    dt = float(np.median(np.diff(t[keep])))
    return statistics.samples_integral_time(ds["Fn_star"].values[keep], dt)


def batching(ds):
    """(integral time, block length, blocks per batch, number of batches) of a run: batches of at
    least ``solver.stats.uncertainty.BATCH_FACTOR`` integral times (``solver.stats.uncertainty.blocks_per_batch``)."""
    parts = block_parts(ds)
    if parts is None:
        return float("nan"), float("nan"), 0, 0
    tau, block = samples_integral_time(ds), block_length(ds)
    m = uncertainty.blocks_per_batch(tau, block)
    return tau, block, m, max(1, parts.shape[0] // m)


def window(ds):
    """(start t*, length t*) of the statistics window (attributes ``spinup_end_t_star`` and
    ``stats_t_star``, else the case's ``case_time_spinup`` and ``case_time_stats``)."""
    start = float(ds.attrs.get("spinup_end_t_star", ds.attrs.get("case_time_spinup", 0.0)))
    length = float(ds.attrs.get("stats_t_star", ds.attrs.get("case_time_stats", 0.0)))
    return start, length


def point_of(ds):
    """(agglomerate, phi, h_over_H) of a run, from its flattened case attributes."""
    a = ds.attrs
    return str(a.get("case_agglomerate")), float(a.get("case_phi", float("nan"))), float(a.get("case_h_over_H", float("nan")))


def seed_of(ds):
    """The seed of a run, from its flattened case attributes (None if the file has none)."""
    s = ds.attrs.get("case_seed")
    return None if s is None else int(s)


def markdown(df, floatfmt="{:.4g}"):
    """A pandas table as GitHub Markdown (no extra dependency)."""
    def cell(v):
        if isinstance(v, float):
            return "" if np.isnan(v) else floatfmt.format(v)
        return str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(cell(c) for c in df.columns) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"
