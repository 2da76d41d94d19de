"""Batch-means intervals (solver/stats/uncertainty.py) and the F_n* statistics built on them
(solver/stats/contact_statistics.py): coverage at the stated rate on a correlated series with a known mean,
too narrow with batches shorter than the integral time, and verdicts that turn "unresolved" when
the noise grows."""
from statistics import NormalDist

import numpy as np
import pytest

from solver.stats import contact_statistics as statistics
from solver.stats import uncertainty as unc

PHI = 0.9
TAU = (1 + PHI) / (1 - PHI)  # integral time of AR(1) x_t = PHI x_{t-1} + e_t, in steps
REPLICAS = 2000


def ar1(rng, n, replicas, phi=PHI):
    """``replicas`` stationary AR(1) series of length n (rows), unit innovations."""
    e = rng.normal(size=(n, replicas))
    x = np.empty_like(e)
    x[0] = e[0] / np.sqrt(1 - phi * phi)  # drawn from the stationary law
    for t in range(1, n):
        x[t] = phi * x[t - 1] + e[t]
    return x.T


def binomial_band(p, n, alpha=1e-3):
    """Two-sided (1 - alpha) band of the fraction of n Bernoulli(p) trials (normal approximation,
    n p (1 - p) = 95 here)."""
    h = NormalDist().inv_cdf(1 - alpha / 2) * np.sqrt(p * (1 - p) / n)
    return p - h, p + h


def mean_interval(x, block, factor):
    """The pipeline of the workflow on one series: sums per block of ``block`` steps, the integral
    time measured from the series, batches of ``factor`` integral times, jackknife interval."""
    nb = x.size // block
    parts = np.column_stack([x[:nb * block].reshape(nb, block).sum(axis=1), np.full(nb, block)])
    tau = unc.integral_time(x)
    m = unc.blocks_per_batch(tau, block, factor)
    return unc.jackknife(lambda t: t[0] / t[1], unc.batches(parts, m)), tau


def coverage(factor, seed):
    rng = np.random.default_rng(seed)
    n = int(20 * unc.BATCH_FACTOR * TAU)  # 20 batches at the true integral time
    hits, taus = 0, []
    for x in ar1(rng, n, REPLICAS):
        iv, tau = mean_interval(x, 5, factor)
        hits += iv.lo <= 0.0 <= iv.hi  # the true mean is 0
        taus.append(tau)
    return hits / REPLICAS, np.median(taus)


def test_ar1_interval_covers_the_true_mean_at_the_stated_rate():
    rate, tau = coverage(unc.BATCH_FACTOR, seed=11)
    lo, hi = binomial_band(unc.LEVEL, REPLICAS)
    assert lo <= rate <= hi, (rate, tau, lo, hi)


def test_batches_shorter_than_the_integral_time_give_too_narrow_intervals():
    rate, _ = coverage(0.05, seed=12)  # batches of one block of 5 steps, TAU = 19
    assert rate < binomial_band(unc.LEVEL, REPLICAS)[0]


def test_jackknife_of_a_mean_is_the_batch_means_error():
    rng = np.random.default_rng(3)
    b = rng.normal(size=(12, 2)) + [0.0, 50.0]
    b[:, 1] = 50.0  # equal batch sizes
    iv = unc.jackknife(lambda t: t[0] / t[1], b)
    means = b[:, 0] / b[:, 1]
    assert iv.value == pytest.approx(means.mean())
    assert iv.se == pytest.approx(means.std(ddof=1) / np.sqrt(12))
    assert iv.hi - iv.value == pytest.approx(2.200985160082949 * iv.se)  # t_{11}, 97.5 %
    one = unc.jackknife(lambda t: t[0] / t[1], b[:1])
    assert np.isnan(one.se) and unc.verdict(unc.difference(one, one)) == "untestable"  # no interval at all


def test_student_t_factors():
    # tables of the t distribution (two-sided 95 %, 99 %) and the normal limit
    for dof, t95, t99 in ((1, 12.7062047, 63.6567412), (2, 4.3026527, 9.9248432), (5, 2.5705818, 4.0321430),
                          (19, 2.0930241, 2.8609346), (120, 1.9799304, 2.6174211)):
        assert unc.t_quantile(0.95, dof) == pytest.approx(t95, rel=1e-7)
        assert unc.t_quantile(0.99, dof) == pytest.approx(t99, rel=1e-7)
    assert unc.t_quantile(0.95, 1e6) == pytest.approx(1.959966, rel=1e-6)
    np.testing.assert_allclose(unc.t_quantile(0.95, np.array([5.7, np.nan, 0.5])), [2.5705818, np.nan, np.nan], rtol=1e-7)


def test_batches_keep_every_block():
    parts = np.arange(23.0)[:, None] * [1.0, 2.0]
    for m in (1, 4, 5, 30):
        out = unc.batches(parts, m)
        assert out.shape[0] == max(1, 23 // m)
        np.testing.assert_allclose(out.sum(axis=0), parts.sum(axis=0))


def blocks_of(rng, widths, per_block=2000):
    """Per-block sufficient sums (statistics.block_parts) of Gaussian F_n* of the given widths."""
    edges = statistics.FN_EDGES
    rows = []
    for w in widths:
        f = rng.normal(0.0, w, per_block)
        rows.append((np.histogram(np.clip(f, -199, 199), edges)[0], f.size, f.sum(), (f * f).sum()))
    c, n, s, s2 = zip(*rows)
    k = len(widths)
    return statistics.block_parts(np.array(c), n, s, s2, np.zeros(k), np.full(k, 100))


@pytest.mark.parametrize("measure", ["std", "p99", "p99_9"])
def test_verdict_flips_to_unresolved_when_the_noise_grows(measure):
    """Widths 6 against 5 in 10 blocks: "yes" in every replica; the same widths on average, each
    block's width modulated at random by a factor exp(N(0, 1)) (a slow change of the flow):
    "unresolved" in most replicas (the bound asks for half); 6000 values per block, so that 0.1 % of a block is more than
    statistics.MIN_BEYOND values."""
    rng = np.random.default_rng(5)
    k, replicas = 10, 40
    est = lambda parts: statistics.estimates(statistics.FN_EDGES, parts, 1, 10, 100.0)[measure]  # noqa: E731
    quiet, noisy = [], []
    for _ in range(replicas):
        d = unc.difference(est(blocks_of(rng, np.full(k, 6.0), 6000)), est(blocks_of(rng, np.full(k, 5.0), 6000)))
        quiet.append((unc.verdict(d, +1), unc.verdict(d, -1)))
        mod = np.exp(rng.normal(0.0, 1.0, (2, k)))
        d = unc.difference(est(blocks_of(rng, 6.0 * mod[0], 6000)), est(blocks_of(rng, 5.0 * mod[1], 6000)))
        noisy.append(unc.verdict(d, +1))
    assert quiet == [("yes", "no")] * replicas
    assert noisy.count("unresolved") >= replicas // 2, noisy


def test_tail_shape_tells_exponential_from_gaussian():
    edges = np.linspace(-200, 200, 8001)
    c = 0.5 * (edges[1:] + edges[:-1])
    w = edges[1] - edges[0]
    lap = np.exp(-np.abs(c) / 4.0) * w
    gauss = np.exp(-c ** 2 / (2 * 6.0 ** 2)) * w
    u = statistics.histogram_percentiles(edges, gauss, [90])[0]
    u = edges[np.argmin(np.abs(edges - u))]
    assert statistics.tail_shape(edges, lap, 8.0, "high") == pytest.approx(1.0, abs=1e-3)
    assert statistics.tail_shape(edges, lap, -8.0, "low") == pytest.approx(1.0, abs=1e-3)
    assert statistics.tail_shape(edges, gauss, u, "high") == pytest.approx(statistics.gaussian_tail_shape(), abs=5e-3)


def test_tail_masses_and_estimates_of_known_blocks():
    edges = statistics.FN_EDGES
    counts = np.histogram([-45.0, -20.0, -10.0, 0.0, 10.0, 29.9, 30.0], edges)[0]
    assert statistics.tail_mass(edges, counts, 10.0) == pytest.approx((3 / 7, 2 / 7))
    assert statistics.tail_mass(edges, counts, 30.0) == pytest.approx((1 / 7, 1 / 7))
    rng = np.random.default_rng(8)
    parts = blocks_of(rng, np.full(20, 5.0))
    parts[:, -2] = 3  # three collisions per block of 100 steps
    est = statistics.estimates(edges, parts, 2, 10, 50.0)
    assert est["collision_rate"].value == pytest.approx(3 / (10 * 2.0))
    # the same count in every batch: no spread, the Poisson error of the 60 collisions remains
    assert est["collision_rate"].se == pytest.approx(np.sqrt(60) / (10 * 2000 / 50.0))
    # no value beyond 40: a tail mass of zero keeps the error of one event; two such cases: unresolved
    n = parts[:, statistics.FN_EDGES.size - 1].sum()
    assert est["P_gt40"].value == 0 and est["P_gt40"].se == pytest.approx(1 / n) and est["P_gt40"].lo == 0
    assert unc.verdict(unc.difference(est["P_gt40"], est["P_gt40"]), +1) == "unresolved"
    assert est["std"].lo < 5.0 < est["std"].hi
    assert est["P_gt10"].lo < 1 - NormalDist().cdf(2.0) < est["P_gt10"].hi
    assert est["p99"].lo < NormalDist().inv_cdf(0.99) * 5 < est["p99"].hi
    assert est["std"].dof == 9
    d = statistics.drift(edges, parts, 2, 10, 50.0)
    assert d["std"].lo < 0 < d["std"].hi


def test_integral_time_of_white_noise_and_of_a_constant():
    rng = np.random.default_rng(2)
    assert unc.integral_time(rng.normal(size=20000), dt=0.1) == pytest.approx(0.1, rel=0.1)
    assert np.isnan(unc.integral_time(np.ones(100)))
    assert unc.blocks_per_batch(float("nan"), 1.0) == 1
    assert unc.blocks_per_batch(0.3, 1.0) == 3  # 8 x 0.3 = 2.4 -> 3 blocks


def test_equilibration_is_detected_past_a_transient_and_near_the_start_of_a_stationary_series():
    """``detect_equilibration``: an AR(1) series (integral time 19 steps, sd 2.29) that starts 10 sd
    off and relaxes over 200 steps: the detected start leaves a bias of the rest's mean below the
    rest's own standard error (sd sqrt(tau / n)); the same series without the transient: a start
    in the first quarter (the rest keeps most of the samples)."""
    rng = np.random.default_rng(21)
    n, sd = 4000, 1 / np.sqrt(1 - PHI ** 2)
    for x in ar1(rng, n, 5):
        drift = 10 * sd * np.exp(-np.arange(n) / 200.0)
        t0, g, neff = unc.detect_equilibration(x + drift)
        t0 = int(t0)
        bias = drift[t0:].mean()
        assert bias < sd * np.sqrt(TAU / (n - t0)), (t0, bias)
        assert neff == pytest.approx((n - t0) / g)
        s0, _, _ = unc.detect_equilibration(x)
        assert s0 < n / 4, s0
    assert np.isnan(unc.detect_equilibration(np.zeros(8))[0])


def test_design_for_finds_the_replicas_that_resolve_the_difference():
    """The replicas per point returned are the first count at which the difference's interval,
    with each point's replica spread held fixed, excludes zero; one fewer does not; a difference
    of zero needs more than the cap; the seed's window scales the standard error by
    sqrt(window / seed_window)."""
    a = unc.replica_interval([1.0, 1.5, 0.7])
    b = unc.replica_interval([0.2, 0.9, 0.5])
    d = a.value - b.value
    des = unc.design_for(a, b, 40.0)
    assert des.half_width == pytest.approx(unc.difference(a, b).hi - d)
    assert des.half_width > abs(d)  # unresolved with three replicas each

    def interval_at(r):  # the same spreads, r replicas per point
        sa, sb = a.se * np.sqrt(a.dof + 1), b.se * np.sqrt(b.dof + 1)
        return unc.difference(unc.Interval(a.value, sa / np.sqrt(r), r - 1, np.nan, np.nan),
                              unc.Interval(b.value, sb / np.sqrt(r), r - 1, np.nan, np.nan))

    r = int(des.replicas)
    assert interval_at(r).lo > 0 and not interval_at(r - 1).lo > 0
    s2 = a.se ** 2 * 3 + b.se ** 2 * 3
    assert des.seed_z == pytest.approx(d / np.sqrt(s2 * 40.0 / 150.0))
    assert unc.design_for(a, a, 40.0).replicas != unc.design_for(a, a, 40.0).replicas  # NaN: never resolved
    one = unc.replica_interval([1.0])
    assert np.isnan(unc.design_for(one, b, 40.0).half_width)
