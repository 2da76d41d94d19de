"""Statistics of the normal contact force F_n* pooled over all contacts at every time step.

The seed condenses "the normal forces in all contact points in all agglomerates at each moment in
time" into PDFs (its Fig. 6). A soft-sphere collision lasts only a few time steps, so sampling the
contacts at the output interval would miss most collision spikes; :class:`ContactStatistics`
is updated at every step of the statistics window instead. It holds

- the histogram of F_n* (fixed bins; values outside are counted in the end bins) and the pooled
  count, sum, sum of squares, minimum and maximum;
- per agglomerate and threshold θ, the time of the first step at which any of its contacts had
  F_n* >= θ (tensile) or F_n* <= -θ (compressive), and the number of upcrossings of θ (a contact
  going from below θ to at or above it between two steps): the breakage outlook of a bond of
  strength θ, without extra runs.

F_n* = F_n / (μ γ̇_w a²), tensile positive (eqs 3-4 and the Appendix of the seed).
"""
import math

import numpy as np

from . import jit

#: bins of the F_n* histogram (width 0.5)
FN_EDGES = np.linspace(-200.0, 200.0, 801)


@jit.kernel
def _accumulate(fn, contact_agg, t_star, edges, counts, moments, prev, thresholds, first, crossings):
    """One step of F_n* values ``fn`` (nc,) into the running statistics (in place).

    ``moments`` = [count, sum, sum of squares, min, max]; ``prev`` (nc,) the previous step's
    values (NaN before the first); ``first`` (2, nθ, n_agg) first-passage times (NaN: not yet),
    ``crossings`` (2, nθ, n_agg) upcrossing counts; index 0 tensile, 1 compressive."""
    nb = counts.size
    lo = edges[0]
    inv_w = nb / (edges[nb] - edges[0])
    nthr = thresholds.size
    for c in range(fn.size):
        v = fn[c]
        b = int(math.floor((v - lo) * inv_w))
        b = min(max(b, 0), nb - 1)
        counts[b] += 1
        moments[0] += 1.0
        moments[1] += v
        moments[2] += v * v
        moments[3] = min(moments[3], v)
        moments[4] = max(moments[4], v)
        a = contact_agg[c]
        p = prev[c]
        for side in range(2):
            x = v if side == 0 else -v
            xp = p if side == 0 else -p
            for k in range(nthr):
                th = thresholds[k]
                if x < th:
                    break  # thresholds ascend
                if math.isnan(first[side, k, a]):
                    first[side, k, a] = t_star
                if not math.isnan(p) and xp < th:
                    crossings[side, k, a] += 1
        prev[c] = v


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


class ContactStatistics:
    """Running F_n* statistics of one run (see the module docstring); checkpointable."""

    def __init__(self, contact_agg, n_agglomerates, thresholds, edges=FN_EDGES):
        self.contact_agg = np.ascontiguousarray(contact_agg, dtype=np.int64)
        self.edges = np.asarray(edges, dtype=np.float64)
        self.thresholds = np.sort(np.asarray(thresholds, dtype=np.float64))
        nthr = self.thresholds.size
        self.counts = np.zeros(self.edges.size - 1, dtype=np.int64)
        self.moments = np.array([0.0, 0.0, 0.0, np.inf, -np.inf])
        self.prev = np.full(self.contact_agg.size, np.nan)
        self.first = np.full((2, nthr, n_agglomerates), np.nan)
        self.crossings = np.zeros((2, nthr, n_agglomerates), dtype=np.int64)
        self.steps = 0

    def add(self, fn_star, t_star):
        """Pool one step's F_n* of every contact (nc,)."""
        _accumulate(np.ascontiguousarray(fn_star, dtype=np.float64), self.contact_agg, float(t_star), self.edges,
                    self.counts, self.moments, self.prev, self.thresholds, self.first, self.crossings)
        self.steps += 1

    _STATE = ("counts", "moments", "prev", "first", "crossings")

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
        return out
