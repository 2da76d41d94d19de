"""Statistics of the normal contact force F_n* pooled over all contacts at every time step.

The seed condenses "the normal forces in all contact points in all agglomerates at each moment in
time" into PDFs (its Fig. 6). A soft-sphere collision lasts only a few time steps, so sampling the
contacts at the output interval would miss most collision spikes; :class:`ContactStatistics`
is updated at every step of the statistics window instead. It holds

- the histogram of F_n* (fixed bins; values outside are counted in the end bins) and the pooled
  count, sum, sum of squares, minimum and maximum;
- the same per time block of ``block_steps`` steps (the case key ``statistics.block``, in
  1/gamma_w), with the collisions of each block: the unit of the batch-means confidence intervals
  (``solver/stats/uncertainty.py``), since the agglomerates of one step are not independent samples and
  consecutive steps are correlated; the blocks sum to the pooled values;
- per agglomerate and threshold θ, the time of the first step at which any of its contacts had
  F_n* >= θ (tensile) or F_n* <= -θ (compressive), and the number of upcrossings of θ (a contact
  going from below θ to at or above it between two steps): the breakage outlook of a bond of
  strength θ, without extra runs;
- the events of the tails: per time block, side and threshold x of :data:`EPISODE_X`, the
  **exceedance episodes** of the agglomerates, declustered by runs (Coles 2001, ch. 5): an
  agglomerate is above x in a step where any of its contacts is; an episode starts at a step
  above x after more than :data:`EPISODE_GAP` (1/gamma_w) without one, so a run of consecutive
  steps above x, and the few steps of one collision that dip below and back, count once;
- the **block maxima**: per time block and agglomerate the largest F_n* (tensile) and the largest
  -F_n* (compressive) of its contacts, the extremes per window of fixed length.

F_n* = F_n / (μ γ̇_w a²), tensile positive (eqs 3-4 and the Appendix of the seed).

From the blocks, :func:`estimates` gives every pooled statistic with its 95 % batch-means
interval (``solver/stats/uncertainty.py``) and :func:`drift` the difference between the two halves of
the window (stationarity).
"""
import math

import numpy as np

from .. import jit
from . import uncertainty

#: bins of the F_n* histogram (width 0.5)
FN_EDGES = np.linspace(-200.0, 200.0, 801)
#: |F_n*| thresholds of the exceedance episodes (the events of the tails)
EPISODE_X = (10.0, 20.0, 30.0, 40.0, 60.0, 80.0)
#: declustering of the episodes: a new one starts only after more than this time (1/gamma_w)
#: below the threshold; a collision spike lasts a few steps (< 0.01/gamma_w at 500 steps per
#: 1/gamma_w), the integral time of F_n* is 1-4/gamma_w
EPISODE_GAP = 0.1


@jit.kernel
def _accumulate(fn, contact_agg, t_star, edges, counts, moments, bcounts, bmoments, prev, thresholds, first,
                crossings, agg_max, bmax, episode_x, last_above, bepisodes, gap):
    """One step of F_n* values ``fn`` (nc,) into the running statistics (in place).

    ``moments`` = [count, sum, sum of squares, min, max], pooled; ``bcounts`` (nb,) and
    ``bmoments`` (5,) the same of the current time block; ``prev`` (nc,) the previous step's
    values (NaN before the first); ``first`` (2, nθ, n_agg) first-passage times (NaN: not yet),
    ``crossings`` (2, nθ, n_agg) upcrossing counts; index 0 tensile, 1 compressive. ``agg_max``
    (2, n_agg) scratch: this step's largest F_n* and -F_n* per agglomerate; ``bmax`` (2, n_agg) the
    block maxima of the current block; ``last_above`` (2, nx, n_agg) t* of the last step above
    each ``episode_x`` (NaN: none), ``bepisodes`` (2, nx) the episodes started in the current
    block (declustered with ``gap``). NaN values (broken bonds) are left out."""
    agg_max[:] = -np.inf
    nb = counts.size
    lo = edges[0]
    inv_w = nb / (edges[nb] - edges[0])
    nthr = thresholds.size
    for c in range(fn.size):
        v = fn[c]
        if math.isnan(v):  # a broken bond (solver/particles/bonds.py) carries no load
            prev[c] = v
            continue
        b = int(math.floor((v - lo) * inv_w))
        b = min(max(b, 0), nb - 1)
        counts[b] += 1
        bcounts[b] += 1
        for m in (moments, bmoments):
            m[0] += 1.0
            m[1] += v
            m[2] += v * v
            m[3] = min(m[3], v)
            m[4] = max(m[4], v)
        a = contact_agg[c]
        p = prev[c]
        for side in range(2):
            x = v if side == 0 else -v
            xp = p if side == 0 else -p
            agg_max[side, a] = max(agg_max[side, a], x)
            for k in range(nthr):
                th = thresholds[k]
                if x < th:
                    break  # thresholds ascend
                if math.isnan(first[side, k, a]):
                    first[side, k, a] = t_star
                if not math.isnan(p) and xp < th:
                    crossings[side, k, a] += 1
        prev[c] = v
    for side in range(2):
        for a in range(agg_max.shape[1]):
            m = agg_max[side, a]
            bmax[side, a] = max(bmax[side, a], m)
            for k in range(episode_x.size):
                if m < episode_x[k]:
                    break  # thresholds ascend
                last = last_above[side, k, a]
                if math.isnan(last) or t_star - last > gap:
                    bepisodes[side, k] += 1
                last_above[side, k, a] = t_star


def histogram_percentiles(edges, counts, qs):
    """Percentiles (0..100) of a histogram, linear within a bin (NaN for an empty histogram)."""
    total = counts.sum()
    if total <= 0:
        return [float("nan")] * len(qs)
    cdf = np.concatenate([[0.0], np.cumsum(counts)]) / total
    out = []
    for q in qs:
        target = q / 100.0
        i = int(np.searchsorted(cdf, target, side="left"))
        i = min(max(i, 1), len(edges) - 1)
        lo, hi = cdf[i - 1], cdf[i]
        frac = 0.0 if hi <= lo else (target - lo) / (hi - lo)
        out.append(float(edges[i - 1] + frac * (edges[i] - edges[i - 1])))
    return out


#: |F_n*| of the tail masses P(F_n* >= x) and P(F_n* < -x) (bin edges: exact from the histogram)
TAIL_X = (10.0, 20.0, 30.0, 40.0)
#: percentiles with intervals (the body 1/99, the tails 0.1/99.9)
PERCENTILES = (0.1, 1.0, 99.0, 99.9)
#: the tails of :func:`tail_shape` start at these percentiles (tensile, compressive)
TAIL_START = (90.0, 10.0)


def gaussian_tail_shape(p=TAIL_START[0]):
    """:func:`tail_shape` of a Gaussian beyond its ``p``-th percentile (0.877 at 90), from the
    moments of the truncated normal: E[Y] = lam - z, E[Y^2] = 1 - z lam + z^2, lam = pdf(z)/(1 - p)."""
    from statistics import NormalDist  # the standard library's (absolute import)

    z = NormalDist().inv_cdf(p / 100.0)
    lam = NormalDist().pdf(z) / (1.0 - p / 100.0)
    return float((1.0 - z * lam + z * z) / (2.0 * (lam - z) ** 2))


def tail_mass(edges, counts, x):
    """(P(F >= x), P(F < -x)) of a histogram with bins [lo, hi): the bins wholly beyond +-x (exact
    where x and -x are bin edges). NaN for an empty histogram."""
    counts = np.asarray(counts, dtype=float)
    n = counts.sum()
    if n <= 0:
        return float("nan"), float("nan")
    return float(counts[edges[:-1] >= x].sum() / n), float(counts[edges[1:] <= -x].sum() / n)


def tail_shape(edges, counts, u, side):
    """Shape of one tail: R = E[Y^2] / (2 E[Y]^2) of the excess Y = F - u over ``u`` (side "high",
    bins at or above u) or Y = u - F (side "low", bins at or below u), from the bin centres (plus
    the bin's own variance w^2/12). R = 1 for an exponential tail at any u (memoryless), 0.877 for a
    Gaussian beyond its 90th percentile (:func:`gaussian_tail_shape`), < 1 lighter, > 1 heavier:
    the Gaussian-against-exponential criterion, a ratio of sums (smooth, so the jackknife gives
    its interval). ``u`` should be a bin edge. NaN with no value in the tail."""
    counts = np.asarray(counts, dtype=float)
    c = 0.5 * (edges[1:] + edges[:-1])
    w = np.diff(edges)
    sel = edges[:-1] >= u - 1e-9 if side == "high" else edges[1:] <= u + 1e-9
    y = (c - u) if side == "high" else (u - c)
    n = counts[sel].sum()
    if n <= 0:
        return float("nan")
    m1 = (counts[sel] * y[sel]).sum() / n
    m2 = (counts[sel] * (y[sel] ** 2 + w[sel] ** 2 / 12.0)).sum() / n
    return float(m2 / (2.0 * m1 * m1)) if m1 > 0 else float("nan")


#: names of the statistics of :func:`estimates`, in order
STAT_NAMES = (("mean", "std") + tuple(f"p{q:g}".replace(".", "_") for q in PERCENTILES)
              + tuple(f"P_gt{x:g}" for x in TAIL_X) + tuple(f"P_lt{x:g}" for x in TAIL_X)
              + ("width_1_99", "width_0_1_99_9", "collision_rate", "tail_shape_tensile", "tail_shape_compressive"))


def block_parts(block_counts, block_count, block_sum, block_sum_sq, block_collisions, block_steps):
    """The per-block sufficient sums as one array (n_blocks, n_bins + 5): histogram counts, count,
    sum, sum of squares, collisions, steps (what :func:`estimates` batches)."""
    return np.column_stack([np.asarray(block_counts, dtype=float)]
                           + [np.asarray(v, dtype=float) for v in (block_count, block_sum, block_sum_sq,
                                                                  block_collisions, block_steps)])


def exposure(n_agglomerates, steps, steps_per_shear_time):
    """Agglomerate time of a window of ``steps`` steps, n_agg steps / T (units 1/gamma_w): what a
    rate per agglomerate per 1/gamma_w divides by; NaN without steps or agglomerates."""
    return n_agglomerates * steps / steps_per_shear_time if steps > 0 and n_agglomerates else np.nan


def _statistics(edges, total, n_agglomerates, steps_per_shear_time, u_high, u_low):
    """All of :data:`STAT_NAMES` from summed sufficient sums (see :func:`block_parts`)."""
    nb = edges.size - 1
    counts = total[:nb]
    n, s, s2, coll, steps = total[nb:]
    if n <= 0:
        return np.full(len(STAT_NAMES), np.nan)
    mean = s / n
    std = math.sqrt(max(s2 / n - mean * mean, 0.0))
    pct = histogram_percentiles(edges, counts, PERCENTILES)
    masses = [tail_mass(edges, counts, x) for x in TAIL_X]
    rate = coll / exposure(n_agglomerates, steps, steps_per_shear_time)
    return np.array([mean, std, *pct, *(m[0] for m in masses), *(m[1] for m in masses), pct[2] - pct[1],
                     pct[3] - pct[0], rate,
                     tail_shape(edges, counts, u_high, "high"), tail_shape(edges, counts, u_low, "low")])


def _tail_starts(edges, parts):
    """Bin edges nearest the pooled 90th and 10th percentiles (fixed for the replicates)."""
    counts = parts[:, :edges.size - 1].sum(axis=0)
    hi, lo = histogram_percentiles(edges, counts, TAIL_START)
    snap = lambda v: float(edges[np.argmin(np.abs(edges - v))]) if np.isfinite(v) else v  # noqa: E731
    return snap(hi), snap(lo)


#: a percentile's interval needs this many values beyond it in every batch (the jackknife of a
#: quantile is only valid when each batch resolves it; the normal-approximation rule n p >= 5)
MIN_BEYOND = 5.0
#: the percentile(s) each statistic depends on
_QUANTILE_OF = {**{f"p{q:g}".replace(".", "_"): (q,) for q in PERCENTILES},
                "width_1_99": (1.0, 99.0), "width_0_1_99_9": (0.1, 99.9)}


def _named(iv, batched, nb, n_agglomerates, steps_per_shear_time, level):
    """{name: Interval} from the vector Interval of the jackknife: a percentile without an interval
    where a batch holds fewer than MIN_BEYOND values beyond it; a tail mass and the collision rate
    with at least the Poisson error of their count, sqrt(max(count, 1)) (events cluster in time,
    so their variance is at least Poisson's; a rare or absent event keeps an error of one event)."""
    n_min = float(batched[:, nb].min()) if batched.shape[0] else 0.0
    n_tot, coll, steps = batched[:, nb].sum(), batched[:, nb + 3].sum(), batched[:, nb + 4].sum()
    agg_time = exposure(n_agglomerates, steps, steps_per_shear_time)
    out = {}
    for i, k in enumerate(STAT_NAMES):
        one = uncertainty.Interval(iv.value[i], iv.se[i], iv.dof, iv.lo[i], iv.hi[i])
        if any(n_min * min(q, 100.0 - q) / 100.0 < MIN_BEYOND for q in _QUANTILE_OF.get(k, ())):
            one = one._replace(se=np.nan, lo=np.nan, hi=np.nan)
        elif k.startswith("P_") and n_tot > 0:
            one = uncertainty.with_floor(one, math.sqrt(max(one.value * n_tot, 1.0)) / n_tot, level)
        elif k == "collision_rate" and agg_time > 0:
            one = uncertainty.with_floor(one, math.sqrt(max(coll, 1.0)) / agg_time, level)
        out[k] = one
    return out


def estimates(edges, parts, m, n_agglomerates, steps_per_shear_time, level=uncertainty.LEVEL, tail_starts=None):
    """{name: :class:`~solver.stats.uncertainty.Interval`} of every statistic of :data:`STAT_NAMES` from the
    time blocks ``parts`` (:func:`block_parts`) merged into batches of ``m`` blocks: batch means with
    the delete-one-batch jackknife (``solver/stats/uncertainty.py``). The collision rate is per agglomerate
    per 1/gamma_w; the widths are p99 - p1 (the body) and p99.9 - p0.1 (the tails); the tail shapes
    (:func:`tail_shape`) start at the pooled 90th / 10th percentiles (or at ``tail_starts``). A
    percentile gets no interval (NaN) where a batch holds fewer than :data:`MIN_BEYOND` values
    beyond it; tail masses and the collision rate keep at least their Poisson error, and their
    intervals are cut at zero."""
    edges = np.asarray(edges, dtype=float)
    u = _tail_starts(edges, parts) if tail_starts is None else tail_starts
    batched = uncertainty.batches(parts, m)
    iv = uncertainty.jackknife(lambda t: _statistics(edges, t, n_agglomerates, steps_per_shear_time, *u),
                               batched, level)
    out = _named(iv, batched, edges.size - 1, n_agglomerates, steps_per_shear_time, level)
    for k, one in out.items():
        if k.startswith("P_") or k == "collision_rate":
            out[k] = one._replace(lo=max(one.lo, 0.0))  # a probability or rate
    return out


def drift(edges, parts, m, n_agglomerates, steps_per_shear_time, level=uncertainty.LEVEL):
    """Stationarity: {name: Interval} of (second half - first half) of the window for every
    statistic of :data:`STAT_NAMES`: each half (the middle block of an odd count left out) batched
    by ``m`` blocks on its own through :func:`estimates` (the tail shapes from the same starts),
    then :func:`solver.stats.uncertainty.difference`. The halves agree where the interval holds zero."""
    edges = np.asarray(edges, dtype=float)
    parts = np.asarray(parts)
    u = _tail_starts(edges, parts)
    h = parts.shape[0] // 2
    first, second = (estimates(edges, p, m, n_agglomerates, steps_per_shear_time, level, u)
                     for p in (parts[:h], parts[parts.shape[0] - h:]))
    return {k: uncertainty.difference(second[k], first[k], level) for k in STAT_NAMES}


def density_band(edges, parts, m, level=uncertainty.LEVEL):
    """Pointwise interval of the PDF of F_n* (counts / (n w)) per bin from the batched blocks."""
    edges = np.asarray(edges, dtype=float)
    nb = edges.size - 1
    w = np.diff(edges)
    return uncertainty.jackknife(lambda t: t[:nb] / (t[nb] * w) if t[nb] > 0 else np.full(nb, np.nan),
                                 uncertainty.batches(parts, m), level)


def samples_integral_time(fn, dt):
    """Integral time (units of ``dt``) of the F_n* samples ``fn`` (n_samples, n_contacts) of the
    window: the larger of those of the contact-averaged F_n* and of the contact-averaged squared
    fluctuation (F_n* - mean)^2 (what the pooled mean and the widths and tails average),
    :func:`solver.stats.uncertainty.integral_time`. NaN without samples."""
    fn = np.asarray(fn, dtype=float)
    if fn.ndim != 2 or fn.shape[0] < 4 or fn.shape[1] == 0:
        return float("nan")
    x1 = fn.mean(axis=1)
    x2 = ((fn - fn.mean()) ** 2).mean(axis=1)
    taus = [uncertainty.integral_time(x, dt) for x in (x1, x2)]
    taus = [t for t in taus if np.isfinite(t)]
    return max(taus) if taus else float("nan")


class ContactStatistics:
    """Running F_n* statistics of one run (see the module docstring); checkpointable.

    ``block_steps``: steps per time block (the window's blocks hold consecutive steps from its
    start; the last one may be shorter), ``n_blocks``: blocks in the window. The defaults put the
    whole window in one block."""

    def __init__(self, contact_agg, n_agglomerates, thresholds, edges=FN_EDGES, block_steps=None, n_blocks=1):
        self.episode_x = np.asarray(EPISODE_X, dtype=np.float64)
        self.contact_agg = np.ascontiguousarray(contact_agg, dtype=np.int64)
        self.edges = np.asarray(edges, dtype=np.float64)
        self.thresholds = np.sort(np.asarray(thresholds, dtype=np.float64))
        nthr = self.thresholds.size
        nb = self.edges.size - 1
        self.counts = np.zeros(nb, dtype=np.int64)
        self.moments = np.array([0.0, 0.0, 0.0, np.inf, -np.inf])
        self.prev = np.full(self.contact_agg.size, np.nan)
        self.first = np.full((2, nthr, n_agglomerates), np.nan)
        self.crossings = np.zeros((2, nthr, n_agglomerates), dtype=np.int64)
        self.steps = 0
        self.n_blocks = int(n_blocks)
        self.block_steps = int(block_steps) if block_steps is not None else np.iinfo(np.int64).max
        if self.n_blocks < 1 or self.block_steps < 1:
            raise ValueError(f"time blocks: need n_blocks >= 1 and block_steps >= 1, got {n_blocks}, {block_steps}")
        self.block_counts = np.zeros((self.n_blocks, nb), dtype=np.int64)
        self.block_moments = np.tile(self.moments, (self.n_blocks, 1))
        self.block_n_steps = np.zeros(self.n_blocks, dtype=np.int64)
        self.block_collisions = np.zeros(self.n_blocks, dtype=np.int64)
        self.collisions = np.zeros(1, dtype=np.int64)  # window collisions at the last step added
        self.agg_max = np.zeros((2, n_agglomerates))  # scratch of one step
        self.block_agg_max = np.full((self.n_blocks, 2, n_agglomerates), -np.inf)
        self.last_above = np.full((2, self.episode_x.size, n_agglomerates), np.nan)
        self.block_episodes = np.zeros((self.n_blocks, 2, self.episode_x.size), dtype=np.int64)

    def add(self, fn_star, t_star, collisions=0):
        """Pool one step's F_n* of every contact (nc,); ``collisions``: contact events counted in the
        statistics window up to the end of this step (cumulative), shared out to the blocks."""
        b = self.steps // self.block_steps
        if b >= self.n_blocks:
            raise IndexError(f"step {self.steps + 1} of the window is past its {self.n_blocks} blocks "
                             f"of {self.block_steps} steps")
        _accumulate(np.ascontiguousarray(fn_star, dtype=np.float64), self.contact_agg, float(t_star), self.edges,
                    self.counts, self.moments, self.block_counts[b], self.block_moments[b], self.prev,
                    self.thresholds, self.first, self.crossings, self.agg_max, self.block_agg_max[b],
                    self.episode_x, self.last_above, self.block_episodes[b], EPISODE_GAP)
        self.block_n_steps[b] += 1
        self.block_collisions[b] += int(collisions) - int(self.collisions[0])
        self.collisions[0] = int(collisions)
        self.steps += 1

    _STATE = ("counts", "moments", "prev", "first", "crossings", "block_counts", "block_moments", "block_n_steps",
              "block_collisions", "collisions", "block_agg_max", "last_above", "block_episodes")

    def get_state(self):
        st = {k: getattr(self, k).copy() for k in self._STATE}
        st["steps"] = np.array(self.steps)
        return st

    def set_state(self, st):
        for k in self._STATE:
            getattr(self, k)[...] = st[k]
        self.steps = int(st["steps"])

    def variables(self):
        """(name, dims, values, units, long_name) of everything the statistics hold, for the file."""
        n, s, s2, mn, mx = self.moments
        side = ("tensile", "compressive")
        out = [
            ("Fn_star_counts", ("Fn_star_bin",), self.counts, "1",
             "steps x contacts per F_n* bin after the spin-up (outside values in the end bins)"),
            ("Fn_star_pooled_count", (), np.int64(n), "1", "F_n* values pooled (steps x contacts)"),
            ("Fn_star_pooled_sum", (), s, "1", "sum of the pooled F_n*"),
            ("Fn_star_pooled_sum_sq", (), s2, "1", "sum of squares of the pooled F_n*"),
            ("Fn_star_pooled_min", (), mn if n else np.nan, "1", "smallest pooled F_n* (most compressive)"),
            ("Fn_star_pooled_max", (), mx if n else np.nan, "1", "largest pooled F_n* (most tensile)"),
        ]
        for i, name in enumerate(side):
            sign = ">=" if i == 0 else "<= -"
            out.append((f"first_passage_{name}", ("threshold", "agglomerate"), self.first[i], "1",
                        f"t* of the first step with a contact of the agglomerate at F_n* {sign}threshold (NaN: never)"))
            out.append((f"crossings_{name}", ("threshold", "agglomerate"), self.crossings[i], "1",
                        f"upcrossings of F_n* {sign}threshold by the agglomerate's contacts"))
        bm = self.block_moments
        empty = bm[:, 0] == 0
        B = ("block",)
        out += [
            ("block_steps", B, self.block_n_steps, "1", "time steps of the statistics window pooled in the time block"),
            ("Fn_star_block_counts", B + ("Fn_star_bin",), self.block_counts, "1",
             "steps x contacts per F_n* bin in the time block (outside values in the end bins)"),
            ("Fn_star_block_count", B, bm[:, 0].astype(np.int64), "1", "F_n* values pooled in the time block"),
            ("Fn_star_block_sum", B, bm[:, 1], "1", "sum of the F_n* pooled in the time block"),
            ("Fn_star_block_sum_sq", B, bm[:, 2], "1", "sum of squares of the F_n* pooled in the time block"),
            ("Fn_star_block_min", B, np.where(empty, np.nan, bm[:, 3]), "1",
             "smallest F_n* of the time block (NaN: empty block)"),
            ("Fn_star_block_max", B, np.where(empty, np.nan, bm[:, 4]), "1",
             "largest F_n* of the time block (NaN: empty block)"),
            ("collisions_block", B, self.block_collisions, "1",
             "contact events (soft-sphere springs engaging) in the time block"),
            ("episode_threshold", ("episode_threshold",), self.episode_x, "1",
             "|F_n*| threshold of the exceedance episodes"),
        ]
        no_step = self.block_n_steps == 0
        for i, name in enumerate(side):
            sign = "F_n*" if i == 0 else "-F_n*"
            bmax = self.block_agg_max[:, i, :]
            out.append((f"Fn_star_block_agg_max_{name}", B + ("agglomerate",),
                        np.where(np.isfinite(bmax) & ~no_step[:, None], bmax, np.nan), "1",
                        f"block maximum: largest {sign} of the agglomerate's contacts in the time block (NaN: none)"))
            out.append((f"episodes_block_{name}", B + ("episode_threshold",), self.block_episodes[:, i, :], "1",
                        f"exceedance episodes of {sign} >= threshold started in the time block, summed over the "
                        f"agglomerates (declustered: a new one after more than {EPISODE_GAP:g}/gamma_w below)"))
        return out
