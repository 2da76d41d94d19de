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
- a two-sided interval from Student's t with k - 1 degrees of freedom.

The integral time comes from the series itself (:func:`integral_time`: the integrated
autocorrelation with Sokal's automatic window). With a window of :data:`SOKAL_WINDOW` and batches
of :data:`BATCH_FACTOR` integral times, the 95 % interval of the mean of an AR(1) series covers
the true mean at the stated rate (``tests/test_uncertainty.py``, many replicas); shorter batches
make it too narrow.

Plain functions on arrays; the F_n* statistics built on them are in ``solver/stats/contact_statistics.py``.
"""
import functools
import math
from statistics import NormalDist  # the standard library's (absolute import)
from typing import NamedTuple

import numpy as np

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


def _t_central(t, nu):
    """P(|T| <= t) of Student's t with integer ``nu`` >= 1 degrees of freedom: the finite series
    in theta = atan(t / sqrt(nu)) (Abramowitz & Stegun 26.7.3-4)."""
    th = math.atan(t / math.sqrt(nu))
    s, c2 = math.sin(th), math.cos(th) ** 2
    if nu % 2:
        term, acc = 1.0, 1.0
        for k in range(1, (nu - 1) // 2):
            term *= c2 * (2 * k) / (2 * k + 1)
            acc += term
        return 2.0 / math.pi * (th + (s * math.cos(th) * acc if nu > 1 else 0.0))
    term, acc = 1.0, 1.0
    for k in range(1, nu // 2):
        term *= c2 * (2 * k - 1) / (2 * k)
        acc += term
    return s * acc


@functools.lru_cache(maxsize=4096)
def _t_factor(level, nu):
    """Two-sided t factor at integer ``nu``: bisection of :func:`_t_central` up to 200 degrees of
    freedom, the Cornish-Fisher expansion in 1/nu about the normal quantile beyond (A&S 26.7.5;
    error < 1e-7 there)."""
    if nu > 200:
        z = NormalDist().inv_cdf(0.5 + 0.5 * level)
        g = [(z ** 3 + z) / 4, (5 * z ** 5 + 16 * z ** 3 + 3 * z) / 96,
             (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / 384]
        return z + sum(gi / nu ** (i + 1) for i, gi in enumerate(g))
    lo, hi = 0.0, 1.0
    while _t_central(hi, nu) < level:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _t_central(mid, nu) < level else (lo, mid)
        if hi - lo < 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def t_quantile(level, dof):
    """Two-sided Student-t factor t: P(|T_dof| <= t) = level; a fractional ``dof`` (Welch) is
    rounded down (the wider interval); NaN for dof < 1 or NaN. Works elementwise on arrays."""
    dof = np.asarray(dof, dtype=float)
    out = np.array([_t_factor(level, int(d)) if np.isfinite(d) and d >= 1 else np.nan for d in dof.ravel()])
    return float(out[0]) if dof.ndim == 0 else out.reshape(dof.shape)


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


def verdict(diff, direction=1):
    """Whether a difference confirms a finding that expects the sign ``direction`` (+1 or -1):
    "yes" when its interval excludes zero on that side, "no" when it excludes zero on the other,
    "unresolved" otherwise (also without an interval)."""
    lo, hi = (diff.lo, diff.hi) if direction > 0 else (-diff.hi, -diff.lo)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "unresolved"
    return "yes" if lo > 0 else ("no" if hi < 0 else "unresolved")


def with_floor(iv, se_floor, level=LEVEL):
    """``iv`` with its standard error raised to at least ``se_floor`` (the interval widened to
    match; degrees of freedom kept): for counts of rare events, whose batch-to-batch spread can be
    zero when they are absent or in one batch only."""
    se = float(np.fmax(iv.se, se_floor))
    if not np.isfinite(iv.se):
        return iv
    t = t_quantile(level, iv.dof)
    return Interval(iv.value, se, iv.dof, iv.value - t * se, iv.value + t * se)


def _gamma_p(a, x):
    """Regularised lower incomplete gamma function P(a, x) = gamma(a, x) / Gamma(a), a > 0, x >= 0:
    its series for x < a + 1, else 1 - the continued fraction of Q(a, x) (modified Lentz; Numerical
    Recipes 6.2), both to double precision."""
    if x <= 0.0:
        return 0.0
    log_front = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:
        term = total = 1.0 / a
        ap = a
        for _ in range(100_000):
            ap += 1.0
            term *= x / ap
            total += term
            if abs(term) < abs(total) * 1e-16:
                break
        return min(1.0, total * math.exp(log_front))
    tiny = 1e-300
    b = x + 1.0 - a
    c, d = 1.0 / tiny, 1.0 / b
    h = d
    for i in range(1, 100_000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return max(0.0, 1.0 - math.exp(log_front) * h)


def _gamma_quantile(a, p):
    """x with P(a, x) = p (0 < p < 1), by bisection (P is increasing in x)."""
    lo, hi = 0.0, max(1.0, 2.0 * a)
    while _gamma_p(a, hi) < p:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _gamma_p(a, mid) < p else (lo, mid)
        if hi - lo <= 1e-13 * hi:
            break
    return 0.5 * (lo + hi)


def poisson_rate_interval(k, exposure, level=LEVEL):
    """:class:`Interval` of the rate k / exposure of a Poisson count ``k`` (events) seen over
    ``exposure`` (e.g. parents x time at risk): Garwood's exact two-sided interval (1936),
    mu_lo = 0 for k = 0, else P(N >= k; mu_lo) = alpha/2, and P(N <= k; mu_hi) = alpha/2, with
    alpha = 1 - level, through P(N >= k; mu) = P(k, mu), the regularised lower incomplete gamma
    function (:func:`_gamma_p`; no scipy), i.e. the chi^2 quantiles chi2(alpha/2; 2k)/2 and
    chi2(1 - alpha/2; 2k + 2)/2. Both limits divided by ``exposure``; ``se`` is sqrt(k)/exposure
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
    lo = 0.0 if k == 0 else _gamma_quantile(k, 0.5 * alpha)
    hi = _gamma_quantile(k + 1, 1.0 - 0.5 * alpha)
    return Interval(k / exposure, math.sqrt(k) / exposure, nan, lo / exposure, hi / exposure)


def _out(v):
    v = np.asarray(v, dtype=float)
    return float(v) if v.ndim == 0 else v
