"""Confidence intervals of statistics of a correlated time series from its time blocks.

The F_n* of one step are not independent samples (the contacts of one agglomerate, and the
agglomerates through the flow and their collisions, are coupled), and consecutive steps are
correlated over the integral time of the force. The unit of the error estimate is therefore a
batch of consecutive time: the method of **batch means** (Schmeiser 1982; Flyvbjerg & Petersen
1989): a statistic's sufficient sums are kept per short time block, consecutive blocks are merged
into ``k`` batches each at least :data:`BATCH_FACTOR` integral times long, so that the batches
are nearly independent, and

- a statistic that is a function of the pooled sums (a mean, a ratio, a standard deviation, a
  percentile of the pooled histogram) gets its standard error from the **delete-one-batch
  jackknife** (Quenouille-Tukey on batches; for a mean of equal batches it is exactly the
  batch-means standard error s/sqrt(k)) and
- a two-sided interval from Student's t with k - 1 degrees of freedom (``scipy.stats.t``).

Across **independent replicas** (runs with different seeds, :func:`replica_interval`) every
statistic of a run gets the t interval of its replica values, R - 1 degrees of freedom, with no
integral time to estimate: the intervals of the tables. :func:`detect_equilibration` checks the
spin-up (Chodera 2016, the start that maximises the effective samples of the rest).

The integral time comes from the series itself (:func:`integral_time`: the integrated
autocorrelation with Sokal's automatic window). With a window of :data:`SOKAL_WINDOW` and batches
of :data:`BATCH_FACTOR` integral times, the 95 % interval of the mean of an AR(1) series covers
the true mean at the stated rate (``tests/test_uncertainty.py``, many replicas); shorter batches
make it too narrow.

Plain functions on arrays; the F_n* statistics built on them are in ``solver/stats/contact_statistics.py``.
"""
import math
from typing import NamedTuple

import numpy as np
from scipy import stats

#: confidence level of every interval
LEVEL = 0.95
#: Sokal's window: the autocorrelation is summed up to the first lag W >= SOKAL_WINDOW * tau(W)
SOKAL_WINDOW = 8.0
#: a batch is at least this many integral times long: at 8 the 95 % interval of the mean of an
#: AR(1) series (integral time 19 steps, 15-20 batches) covered the true mean in 95.0 % of 8000
#: replicas, at 5 in 94.2 % (adjacent batch means still correlated)
BATCH_FACTOR = 8.0


class Interval(NamedTuple):
    """An estimate with its standard error, degrees of freedom and two-sided confidence interval
    (NaN where the data cannot give one: fewer than two batches). Fields may be arrays."""
    value: object
    se: object
    dof: float
    lo: object
    hi: object


def t_quantile(level, dof):
    """Two-sided Student-t factor t: P(|T_dof| <= t) = level (``scipy.stats.t``); a fractional
    ``dof`` (Welch) is rounded down (the wider interval); NaN for dof < 1 or NaN. Works
    elementwise on arrays."""
    dof = np.asarray(dof, dtype=float)
    ok = np.isfinite(dof) & (dof >= 1)
    with np.errstate(invalid="ignore"):
        out = np.where(ok, stats.t.ppf(0.5 + 0.5 * level, np.floor(np.where(ok, dof, 1.0))), np.nan)
    return float(out) if dof.ndim == 0 else out


def autocorrelation(x):
    """Normalised autocorrelation rho(k), k = 0..n-1, of the series ``x`` (n,) about its mean,
    or pooled over the columns of ``x`` (n, m) (each about its own mean); FFT, biased estimator."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    n = x.shape[0]
    x = x - x.mean(axis=0)
    f = np.fft.rfft(x, 2 * n, axis=0)
    acf = np.fft.irfft(f * np.conj(f), axis=0)[:n].sum(axis=1)
    return acf / acf[0] if acf[0] > 0 else np.full(n, np.nan)


def integral_time(x, dt=1.0, window=SOKAL_WINDOW):
    """Integrated autocorrelation time tau = dt (1 + 2 sum_{k=1..W} rho(k)) of a series sampled
    every ``dt`` (``x`` (n,) or columns (n, m), see :func:`autocorrelation`), with Sokal's automatic
    window: W the first lag with W >= ``window`` tau(W)/dt (all lags if none). ``tau`` is the time
    per independent sample: Var(mean over T) ~ Var(x) tau / T for T >> tau. NaN for a constant or
    too short series."""
    x = np.asarray(x, dtype=float)
    if x.shape[0] < 4:
        return float("nan")
    rho = autocorrelation(x)
    if not np.isfinite(rho[0]):
        return float("nan")
    tau = 1.0 + 2.0 * np.cumsum(rho[1:])
    lags = np.arange(1, rho.size)
    ok = np.flatnonzero(lags >= window * tau)
    return float(dt * max(tau[ok[0]] if ok.size else tau[-1], 1e-12))


def detect_equilibration(x, dt=1.0, n_starts=50, min_rest=0.25):
    """The start of the equilibrated part of a series (a run's spin-up check; Chodera 2016, as
    ``pymbar.timeseries.detect_equilibration``): among ``n_starts`` candidate starts t0 evenly
    spaced over the first ``1 - min_rest`` of ``x`` (n,), the one that maximises the effective
    sample count of the rest, N_eff(t0) = (n - t0) / g(t0), g the statistical inefficiency
    (:func:`integral_time` of ``x[t0:]`` in samples, at least 1). Returns (t0 in units of ``dt``
    from the start, g in samples, N_eff). A transient at the start inflates g of every rest that
    holds it, so the best start lies past it; a stationary series gives t0 near 0. NaN for a
    series shorter than 16 samples."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if n < 16:
        return float("nan"), float("nan"), float("nan")
    starts = np.unique(np.linspace(0, int(n * (1.0 - min_rest)), n_starts).astype(int))
    best = (-1.0, 0, 1.0)
    for t0 in starts:
        g = integral_time(x[t0:])
        g = max(g, 1.0) if np.isfinite(g) else float(n - t0)
        neff = (n - t0) / g
        if neff > best[0]:
            best = (neff, int(t0), g)
    neff, t0, g = best
    return float(t0 * dt), float(g), float(neff)


def blocks_per_batch(tau, block, factor=BATCH_FACTOR):
    """Blocks of length ``block`` merged into one batch: the fewest that span ``factor`` integral
    times ``tau`` (1 if tau is NaN or shorter)."""
    if not np.isfinite(tau) or tau <= 0:
        return 1
    return max(1, int(math.ceil(factor * tau / block - 1e-9)))


def batches(parts, m):
    """Sums over consecutive groups of the blocks ``parts`` (n, ...): n // m batches (at least 1)
    of m or m + 1 blocks each (the remainder shared out from the end: no block is dropped)."""
    parts = np.asarray(parts)
    n = parts.shape[0]
    k = max(1, n // max(1, int(m)))
    return np.stack([g.sum(axis=0) for g in np.array_split(parts, k)]) if n else parts


def jackknife(stat, parts, level=LEVEL):
    """:class:`Interval` of ``stat(total)`` from the batches ``parts`` (k, ...) of its sufficient sums
    (``total`` = their sum): the delete-one-batch jackknife standard error
    se^2 = (k - 1)/k sum_i (theta_(i) - mean theta_(.))^2, theta_(i) = stat(total - parts[i]), and
    value -/+ t_{k-1} se. ``stat`` may return an array (each element its own interval)."""
    parts = np.asarray(parts, dtype=float)
    k = parts.shape[0]
    total = parts.sum(axis=0)
    value = np.asarray(stat(total), dtype=float)
    if k < 2:
        nan = np.full_like(value, np.nan)
        return Interval(_out(value), _out(nan), float("nan"), _out(nan), _out(nan))
    loo = np.stack([np.asarray(stat(total - p), dtype=float) for p in parts])
    with np.errstate(invalid="ignore"):
        se = np.sqrt((k - 1) / k * ((loo - loo.mean(axis=0)) ** 2).sum(axis=0))
    t = t_quantile(level, k - 1)
    return Interval(_out(value), _out(se), float(k - 1), _out(value - t * se), _out(value + t * se))


def difference(a, b, level=LEVEL):
    """:class:`Interval` of a.value - b.value for independent estimates (two runs): standard errors
    in quadrature, Welch-Satterthwaite degrees of freedom."""
    d = np.asarray(a.value, dtype=float) - np.asarray(b.value, dtype=float)
    va, vb = np.asarray(a.se, dtype=float) ** 2, np.asarray(b.se, dtype=float) ** 2
    se = np.sqrt(va + vb)
    with np.errstate(invalid="ignore", divide="ignore"):
        dof = (va + vb) ** 2 / (va ** 2 / a.dof + vb ** 2 / b.dof)
        dof = np.where(va + vb > 0, dof, np.fmin(a.dof, b.dof))
    t = t_quantile(level, dof)
    return Interval(_out(d), _out(se), _out(dof), _out(d - t * se), _out(d + t * se))


#: the verdict kinds of a comparison (:func:`verdict`)
VERDICTS = ("yes", "no", "unresolved", "untestable")


def verdict(diff, direction=1):
    """Whether a difference confirms a finding that expects the sign ``direction`` (+1 or -1):
    "yes" when its interval excludes zero on that side, "no" when it excludes zero on the other,
    "unresolved" when it holds zero, "untestable" when there is no interval (a side without one:
    one replica, too few batches, no events)."""
    lo, hi = (diff.lo, diff.hi) if direction > 0 else (-diff.hi, -diff.lo)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "untestable"
    return "yes" if lo > 0 else ("no" if hi < 0 else "unresolved")


class Design(NamedTuple):
    """What a comparison of two points asks of the study (:func:`design_for`): ``half_width`` the
    smallest difference its interval could tell from zero (t se of the difference), ``replicas``
    the replicas per point, at the same window, at which the difference measured would be
    resolved (NaN where it would take more than the cap, or without an interval), ``seed_z`` the
    difference over the standard error one run per point of ``seed_window`` would have had (the
    seed's design: it resolves the difference where |seed_z| exceeds the normal quantile; with
    one run per point it gives no interval of its own)."""
    half_width: float
    replicas: float
    seed_z: float


def design_for(a, b, window, seed_window=150.0, level=LEVEL, cap=1000):
    """:class:`Design` of the difference of two points' replica intervals ``a`` and ``b``
    (:func:`replica_interval`, R = dof + 1 replicas of ``window`` each). Each point's replica
    standard deviation s (se sqrt(R)) is taken as known: R' replicas per point give se' =
    sqrt((s_a^2 + s_b^2) / R') and Welch's degrees of freedom (R' - 1) (s_a^2 + s_b^2)^2 / (s_a^4 +
    s_b^4); one run of ``seed_window`` per point gives se = sqrt((s_a^2 + s_b^2) window /
    seed_window) (the variance of a run statistic taken as inversely proportional to its window).
    NaN fields where a side has no interval."""
    nan = float("nan")
    d = float(a.value) - float(b.value)
    sa2 = float(a.se) ** 2 * (float(a.dof) + 1.0)
    sb2 = float(b.se) ** 2 * (float(b.dof) + 1.0)
    if not (math.isfinite(d) and math.isfinite(sa2) and math.isfinite(sb2) and sa2 + sb2 > 0):
        return Design(nan, nan, nan)
    diff = difference(a, b, level)
    half = float(diff.hi - diff.value)
    shape = (sa2 + sb2) ** 2 / (sa2 ** 2 + sb2 ** 2)  # Welch dof per replica - 1, between 1 and 2
    need = nan
    for r in range(2, cap + 1):
        if float(t_quantile(level, (r - 1) * shape)) * math.sqrt((sa2 + sb2) / r) < abs(d):
            need = float(r)
            break
    seed_se = math.sqrt((sa2 + sb2) * float(window) / float(seed_window))
    return Design(half, need, d / seed_se)


def replica_interval(values, level=LEVEL):
    """:class:`Interval` of the mean of independent replica values (one per run, e.g. one seed
    each after its own spin-up): the mean, se = s / sqrt(R), Student t with R - 1 degrees of
    freedom (``scipy.stats.t``); valid for any statistic of a run (a quantile, a maximum, a rate)
    without an integral time. NaN values (runs that give none) are left out; with fewer than two
    values the interval is NaN."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    r = v.size
    nan = float("nan")
    if r == 0:
        return Interval(nan, nan, nan, nan, nan)
    mean = float(v.mean())
    if r < 2:
        return Interval(mean, nan, nan, nan, nan)
    se = float(v.std(ddof=1) / math.sqrt(r))
    t = t_quantile(level, r - 1)
    return Interval(mean, se, float(r - 1), mean - t * se, mean + t * se)


def with_floor(iv, se_floor, level=LEVEL):
    """``iv`` with its standard error raised to at least ``se_floor`` (the interval widened to
    match; degrees of freedom kept): for counts of rare events, whose batch-to-batch spread can be
    zero when they are absent or in one batch only."""
    se = float(np.fmax(iv.se, se_floor))
    if not np.isfinite(iv.se):
        return iv
    t = t_quantile(level, iv.dof)
    return Interval(iv.value, se, iv.dof, iv.value - t * se, iv.value + t * se)


def poisson_rate_interval(k, exposure, level=LEVEL):
    """:class:`Interval` of the rate k / exposure of a Poisson count ``k`` (events) seen over
    ``exposure`` (e.g. parents x time at risk): Garwood's exact two-sided interval (1936),
    mu_lo = 0 for k = 0, else P(N >= k; mu_lo) = alpha/2, and P(N <= k; mu_hi) = alpha/2, with
    alpha = 1 - level: the chi^2 quantiles chi2(alpha/2; 2k)/2 and chi2(1 - alpha/2; 2k + 2)/2
    (``scipy.stats.chi2``). Both limits divided by ``exposure``; ``se`` is sqrt(k)/exposure
    (``dof`` NaN). It covers the true rate in at least ``level`` of repeats (conservative: the count
    is discrete). All NaN for a non-positive or non-finite exposure."""
    if isinstance(k, float) and k.is_integer():
        k = int(k)
    if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 0:
        raise ValueError(f"k = {k!r} is outside the allowed range: integer >= 0")
    k = int(k)
    exposure = float(exposure)
    nan = float("nan")
    if not (math.isfinite(exposure) and exposure > 0):
        return Interval(nan, nan, nan, nan, nan)
    alpha = 1.0 - float(level)
    lo = 0.0 if k == 0 else float(stats.chi2.ppf(0.5 * alpha, 2 * k)) / 2.0
    hi = float(stats.chi2.ppf(1.0 - 0.5 * alpha, 2 * k + 2)) / 2.0
    return Interval(k / exposure, math.sqrt(k) / exposure, nan, lo / exposure, hi / exposure)


def _out(v):
    v = np.asarray(v, dtype=float)
    return float(v) if v.ndim == 0 else v
