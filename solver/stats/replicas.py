"""Statistics of one run, and their intervals across independent replicas of a study point.

A run's F_n* statistics (``solver/stats/contact_statistics.py``) come from one window of a few
integral times of the force: the batch means inside it give too few batches for an interval that
holds its coverage (``tests/test_coverage.py``). The study therefore runs every point R times with
different seeds (each after its own spin-up, ``replicas:`` of the workflow), and every statistic
gets the Student-t interval of its R replica values (:func:`solver.stats.uncertainty.replica_interval`).

Per run (:func:`run_values`), besides the pooled statistics of
:data:`~solver.stats.contact_statistics.STAT_NAMES`:

- **event rates** ``rate_gt<x>`` / ``rate_lt<x>``: the declustered exceedance episodes of F_n* >= x
  (tensile) or F_n* <= -x (compressive) per agglomerate per 1/gamma_w, x in
  :data:`~solver.stats.contact_statistics.EPISODE_X` (counts of events, not of steps x contacts);
- **block maxima** ``blockmax_<side>_mean`` / ``_p90``: the mean and the 90th percentile of the
  largest F_n* (tensile), -F_n* (compressive) or |F_n*| (abs) per agglomerate per time block of
  fixed length (``statistics.block``): the extremes as a distribution of fixed-window maxima, not
  the largest value of the whole run (which grows with its length and its number of contacts).

:func:`point_intervals` turns the replica values of one point into one :class:`Interval` per
statistic; a count whose replicas agree exactly (rare events: often all zero) gets Garwood's
Poisson interval on the pooled count instead of the empty t interval.
"""
import numpy as np

from . import contact_statistics as cs
from . import uncertainty

SIDES = ("tensile", "compressive")
#: event rates per agglomerate per 1/gamma_w
EVENT_NAMES = tuple(f"rate_gt{x:g}" for x in cs.EPISODE_X) + tuple(f"rate_lt{x:g}" for x in cs.EPISODE_X)
#: the block-maxima statistics
MAXIMA_NAMES = tuple(f"blockmax_{side}_{q}" for side in SIDES + ("abs",) for q in ("mean", "p90"))
#: every statistic of a run with a replica interval
POINT_NAMES = cs.STAT_NAMES + EVENT_NAMES + MAXIMA_NAMES


def block_maxima(block_agg_max, block_steps):
    """{side: block maxima (flat, finite)} of the whole time blocks of a run: ``block_agg_max``
    (n_blocks, 2, n_agg) per block, side (tensile, compressive) and agglomerate, ``block_steps``
    (n_blocks,) the steps of each block; a last block shorter than the others is left out (its
    maxima are of a shorter window). ``abs``: the larger of the two sides."""
    bm = np.asarray(block_agg_max, dtype=float)
    steps = np.asarray(block_steps)
    full = steps == steps.max() if steps.size else steps.astype(bool)
    bm = bm[full]
    out = {side: bm[:, i].ravel() for i, side in enumerate(SIDES)}
    out["abs"] = np.fmax(bm[:, 0], bm[:, 1]).ravel()
    return {k: v[np.isfinite(v)] for k, v in out.items()}


def run_values(edges, parts, episodes, block_agg_max, n_agglomerates, steps_per_shear_time):
    """(values, counts) of one run: {name: value} of every statistic of :data:`POINT_NAMES`, and
    {name: events} of those that count events (the episodes behind each rate, the values beyond
    each tail mass, the collisions), for the Poisson floor of :func:`point_intervals`.

    ``parts``: the time blocks (``contact_statistics.block_parts``); ``episodes`` (n_blocks, 2,
    n_x) the episodes started per block, side and threshold; ``block_agg_max`` (n_blocks, 2,
    n_agg) the block maxima."""
    edges = np.asarray(edges, dtype=float)
    parts = np.asarray(parts, dtype=float)
    nb = edges.size - 1
    total = parts.sum(axis=0)
    u = cs._tail_starts(edges, parts)
    values = dict(zip(cs.STAT_NAMES, cs._statistics(edges, total, n_agglomerates, steps_per_shear_time, *u)))
    n, steps = total[nb], total[nb + 4]
    exposure = cs.exposure(n_agglomerates, steps, steps_per_shear_time)
    counts = {"collision_rate": total[nb + 3]}
    for x in cs.TAIL_X:
        hi, lo = cs.tail_mass(edges, total[:nb], x)
        counts[f"P_gt{x:g}"], counts[f"P_lt{x:g}"] = hi * n, lo * n
    ep = np.asarray(episodes, dtype=float).sum(axis=0)  # (2, n_x)
    for i, x in enumerate(cs.EPISODE_X):
        for side, name in ((0, f"rate_gt{x:g}"), (1, f"rate_lt{x:g}")):
            counts[name] = ep[side, i]
            values[name] = ep[side, i] / exposure if exposure > 0 else np.nan
    for side, m in block_maxima(block_agg_max, parts[:, nb + 4]).items():
        values[f"blockmax_{side}_mean"] = float(m.mean()) if m.size else np.nan
        values[f"blockmax_{side}_p90"] = float(np.quantile(m, 0.9)) if m.size else np.nan
    return values, {**counts, "_n": n, "_exposure": exposure}


def point_intervals(runs, level=uncertainty.LEVEL):
    """{name: Interval} of one study point from its replicas ``runs`` [(values, counts) of
    :func:`run_values`]: the replica mean with the Student-t interval of R - 1 degrees of freedom
    (:func:`solver.stats.uncertainty.replica_interval`); NaN intervals with one replica. An event
    rate, a tail mass or the collision rate whose replica values agree exactly (se = 0: no events,
    or the same count in every replica) gets Garwood's exact Poisson interval of the pooled count
    over the pooled exposure (values x contacts for a tail mass) instead; their intervals are cut
    at zero. (Garwood's interval alone under-covers where the events cluster, the t interval alone
    is empty where the replicas agree: ``tests/test_coverage.py``.)"""
    out = {}
    n_tot = sum(c["_n"] for _, c in runs)
    e_tot = sum(c["_exposure"] for _, c in runs if np.isfinite(c["_exposure"]))
    for name in POINT_NAMES:
        iv = uncertainty.replica_interval([v[name] for v, _ in runs], level)
        if name in runs[0][1] and iv.se == 0:
            count = int(round(sum(c[name] for _, c in runs)))
            scale = n_tot if name.startswith("P_") else e_tot
            g = uncertainty.poisson_rate_interval(count, scale, level)
            # its half-width as a t standard error, so that a difference of two points carries it
            iv = iv._replace(se=(g.hi - g.lo) / (2.0 * uncertainty.t_quantile(level, iv.dof)), lo=g.lo, hi=g.hi)
        if name in runs[0][1] and np.isfinite(iv.lo):
            iv = iv._replace(lo=max(iv.lo, 0.0))
        out[name] = iv
    return out
