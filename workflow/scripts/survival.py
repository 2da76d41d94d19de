"""First events per parent agglomerate compared as survival data (the breakage study,
``breakage_study.py``): a parent's time is measured from when its bonds become active (the end of
the spin-up) to its first event (first bond failure, or first passage of F_n* over a threshold),
right-censored at the end of a common window. Plain functions on arrays, from maintained libraries:

- :func:`cut`: the times of one run cut to a window (an event after its end is censored there);
- :func:`kaplan_meier`: the Kaplan-Meier survival curve with Greenwood's variance on the
  log(-log S) scale (``scipy.stats.ecdf`` on ``scipy.stats.CensoredData``, method ``log-log``);
- :func:`rate_test`: two Poisson rates (events over time at risk) compared by the conditional
  binomial test, exact (``scipy.stats.binomtest``), with the exact interval of their ratio;
- :func:`logrank_p`: the log-rank test of two survival curves (``scipy.stats.logrank``), which
  needs no constant rate;
- :func:`split`: the events of the start-up transient (the first :data:`EARLY`) apart from the rest."""
import warnings
from typing import NamedTuple

import numpy as np
from scipy import stats

from solver.stats import uncertainty

#: the start-up transient after the bonds become active (1/gamma_w): its events are reported apart
EARLY = 1.0


def cut(times, start, window):
    """(durations, observed) of events at t* ``times`` (NaN: none seen) measured from ``start``:
    an event at most ``window`` after ``start`` is observed at its time, any later one (or none) is
    censored at ``window``."""
    u = np.asarray(times, dtype=float) - float(start)
    observed = np.isfinite(u) & (u <= window * (1 + 1e-12))
    return np.where(observed, np.clip(u, 0.0, window), float(window)), observed


def split(durations, observed, after=EARLY):
    """(events at or before ``after``, events after it, time at risk after it): a parent is at risk
    after ``after`` from then to its event or censoring, if it had none before."""
    d = np.asarray(durations, dtype=float)
    ev = np.asarray(observed, dtype=bool)
    early = int((ev & (d <= after)).sum())
    return early, int(ev.sum()) - early, float(np.clip(d - after, 0.0, None).sum())


class Survival(NamedTuple):
    """A Kaplan-Meier curve as steps: S = ``s[i]`` on [``t[i]``, ``t[i + 1]``), from t = 0 (S = 1);
    ``lo``, ``hi`` the pointwise confidence band (NaN where S is 0 or 1: undefined on the log-log
    scale)."""
    t: np.ndarray
    s: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def at(self, x):
        """(S, lo, hi) at ``x`` (right-continuous); NaN before 0."""
        i = int(np.searchsorted(self.t, x, side="right")) - 1
        if i < 0:
            return float("nan"), float("nan"), float("nan")
        return float(self.s[i]), float(self.lo[i]), float(self.hi[i])


def kaplan_meier(durations, observed, level=uncertainty.LEVEL):
    """:class:`Survival` of right-censored ``durations`` (``observed`` False: censored there):
    S(t) = prod over event times t_i <= t of (1 - d_i / n_i), d_i events among the n_i at risk
    (events before censorings at a tied time); the band exp(-exp(log(-log S) -/+ z sigma)) with
    sigma^2 = sum d_i / (n_i (n_i - d_i)) / log(S)^2 (Greenwood; Kalbfleisch & Prentice)."""
    d = np.asarray(durations, dtype=float)
    ev = np.asarray(observed, dtype=bool)
    if d.size == 0:
        nan = np.array([np.nan])
        return Survival(np.array([0.0]), nan, nan, nan)
    sf = stats.ecdf(stats.CensoredData.right_censored(d, ~ev)).sf
    with warnings.catch_warnings():  # undefined (NaN) where S is 0 or 1: said in Survival
        warnings.simplefilter("ignore", RuntimeWarning)
        band = sf.confidence_interval(level, method="log-log")
    s = np.concatenate([[1.0], sf.probabilities])
    undefined = (s <= 0) | (s >= 1)
    lo = np.concatenate([[np.nan], band.low.probabilities])
    hi = np.concatenate([[np.nan], band.high.probabilities])
    t = np.concatenate([[0.0], sf.quantiles])
    if t.size > 1 and t[1] == 0.0:  # an event or censoring at 0 itself: S starts there
        t, s, lo, hi, undefined = t[1:], s[1:], lo[1:], hi[1:], undefined[1:]
    return Survival(t, s, np.where(undefined, np.nan, lo), np.where(undefined, np.nan, hi))


class RateComparison(NamedTuple):
    """Ratio of two rates with its interval, and the p-value of equal rates."""
    ratio: float
    lo: float
    hi: float
    p_value: float


def rate_test(k1, e1, k2, e2, level=uncertainty.LEVEL):
    """Two Poisson rates k1 / e1 and k2 / e2 (events over exposure) compared: given the k1 + k2
    events, k1 ~ Binomial(k1 + k2, e1 / (e1 + e2)) when the rates are equal; the two-sided exact
    p-value of that (``scipy.stats.binomtest``: the outcomes no likelier than k1), and the rate
    ratio (k1 / e1) / (k2 / e2) with the exact conditional interval (Clopper-Pearson's interval
    (p_lo, p_hi) of the binomial proportion, mapped by p / (1 - p) x e2 / e1). All NaN without
    events or exposure (untestable)."""
    k1, k2, e1, e2 = int(k1), int(k2), float(e1), float(e2)
    nan = float("nan")
    if k1 + k2 == 0 or not (e1 > 0 and e2 > 0):
        return RateComparison(nan, nan, nan, nan)
    res = stats.binomtest(k1, k1 + k2, e1 / (e1 + e2))
    ci = res.proportion_ci(level, method="exact")

    def ratio(p):
        return float("inf") if p >= 1 else p / (1 - p) * e2 / e1

    return RateComparison(ratio(k1 / (k1 + k2)), ratio(ci.low), ratio(ci.high), float(res.pvalue))


def logrank_p(first, second):
    """Two-sided p-value of the log-rank test of two samples, each (durations, observed)
    (``scipy.stats.logrank``); NaN without any event."""
    (d1, ev1), (d2, ev2) = first, second
    if not (np.any(ev1) or np.any(ev2)) or len(d1) == 0 or len(d2) == 0:
        return float("nan")
    x, y = (stats.CensoredData.right_censored(np.asarray(d, float), ~np.asarray(e, bool))
            for d, e in ((d1, ev1), (d2, ev2)))
    return float(stats.logrank(x, y).pvalue)


def differ(p_value, level=uncertainty.LEVEL):
    """Verdict on "the two rates differ": "yes" where the test rejects equal rates at 1 - ``level``,
    "unresolved" where it does not (no difference resolved, not shown equal), "untestable" where
    there is no test (no events)."""
    if not np.isfinite(p_value):
        return "untestable"
    return "yes" if p_value < 1 - level else "unresolved"
