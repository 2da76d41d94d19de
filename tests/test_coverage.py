"""Coverage of the 95 % intervals of the tables (``solver/stats/replicas.py``) on a synthetic
process with what the F_n* of a run has: an AR(1) body per contact, a slow common mode shared by
all contacts (the flow), and short spikes at random times on single contacts (collisions, one
or two samples long, random sign and exponential size). The replicas and the window are those of
the default study (``config/config.yaml``: the fewest replicas, above one, of any of its points,
``study.interval_replicas``, and ``profile.time.stats``), at a coarse
20 samples per 1/gamma_w; each statistic goes through the tables' path (histogram time blocks,
``replicas.run_values``, ``replicas.point_intervals``).

Each interval must hold the true value in 95 % of the experiments within a binomial band (the
test can fail: too few replicas, a biased estimator or a clustered count would move it out),
and the intervals the tables do not use are shown to under-cover: batch means inside one run
with batches shorter than the integral time, and Garwood's Poisson interval on a count of
episodes that cluster (the common mode)."""
import os
import sys
from statistics import NormalDist

import numpy as np
import pytest
import yaml
from scipy import signal

from solver.stats import contact_statistics as cs
from solver.stats import replicas
from solver.stats import uncertainty as unc
from tests.workflow import synth

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "workflow", "scripts"))
import study  # noqa: E402  (workflow/scripts/study.py)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
with open(os.path.join(ROOT, "config", "config.yaml")) as _fh:
    _DEFAULT = yaml.safe_load(_fh)
R = study.interval_replicas(_DEFAULT)  # the fewest replicas any interval of the default study comes from
WINDOW = float(_DEFAULT["profile"]["time"]["stats"])  # its statistics window, 1/gamma_w
T = 20  # samples per 1/gamma_w (coarse: the statistics depend on times in units of 1/gamma_w)
N_AGG, PER = 8, 3  # agglomerates, contacts each
TAU_BODY, SD_BODY = 1.0, 4.0  # integral time (1/gamma_w) and sd of each contact's AR(1) body
TAU_COMMON, SD_COMMON = 2.5, 3.0  # the common mode (the measured integral times are 1.2-3.6)
SPIKES, SPIKE_SIZE = 0.5, 15.0  # spikes per agglomerate per 1/gamma_w, their mean size
EXPERIMENTS = 400  # experiments of R replicas each
#: the statistics checked, with their names in replicas.POINT_NAMES
CHECKED = ("mean", "std", "p99_9", "rate_gt10", "rate_gt20", "blockmax_tensile_mean")


def ar1(rng, shape, tau, sd):
    """Stationary AR(1) series along the last axis with integral time ``tau`` (1/gamma_w) and
    standard deviation ``sd``: x_t = phi x_(t-1) + e_t, tau = (1 + phi) / (1 - phi) / T."""
    phi = (tau * T - 1.0) / (tau * T + 1.0)
    e = rng.normal(0.0, sd * np.sqrt(1.0 - phi * phi), shape)
    zi = rng.normal(0.0, sd, shape[:-1] + (1,)) * phi  # the stationary start
    return signal.lfilter([1.0], [1.0, -phi], e, axis=-1, zi=zi)[0]


def process(rng, runs, steps):
    """F_n* of ``runs`` runs: (runs, steps, contacts)."""
    nc = N_AGG * PER
    f = ar1(rng, (runs, nc, steps), TAU_BODY, SD_BODY) + ar1(rng, (runs, 1, steps), TAU_COMMON, SD_COMMON)
    f = np.ascontiguousarray(np.swapaxes(f, 1, 2))
    hit = rng.random((runs, steps, N_AGG)) < SPIKES / T  # a spike starts on one contact of the agglomerate
    r, t, a = np.nonzero(hit)
    c = a * PER + rng.integers(0, PER, a.size)
    size = rng.exponential(SPIKE_SIZE, a.size) * rng.choice([-1.0, 1.0], a.size)
    long = rng.random(a.size) < 0.5  # one or two samples long
    f[r, t, c] += size
    keep = long & (t + 1 < steps)
    f[r[keep], t[keep] + 1, c[keep]] += size[keep]
    return f


def run_stats(f):
    """[(values, counts)] of ``replicas.run_values`` of each run of ``f`` (runs, steps, contacts),
    through the time blocks of 1/gamma_w the solver keeps (histogram, moments, episodes, block maxima)."""
    runs, steps, nc = f.shape
    nb = steps // T
    edges = cs.FN_EDGES
    nbins = edges.size - 1
    b = np.clip(np.floor((f - edges[0]) * nbins / (edges[-1] - edges[0])).astype(np.int64), 0, nbins - 1)
    block = (np.arange(steps) // T)[None, :, None]
    idx = (np.arange(runs)[:, None, None] * nb + block) * nbins + b
    counts = np.bincount(idx.ravel(), minlength=runs * nb * nbins).reshape(runs, nb, nbins)
    fb = f.reshape(runs, nb, T * nc)
    parts = np.concatenate([counts, np.full((runs, nb, 1), T * nc), fb.sum(axis=2)[..., None],
                            (fb ** 2).sum(axis=2)[..., None], np.zeros((runs, nb, 1)), np.full((runs, nb, 1), T)],
                           axis=2).astype(float)
    m = synth.agg_max(f.reshape(runs * steps, nc), PER).reshape(runs, steps, 2, N_AGG)
    starts = synth.episode_starts(np.moveaxis(m, 1, 0), T)  # (steps, runs, 2, n_x, n_agg)
    episodes = starts.sum(axis=-1).reshape(nb, T, runs, 2, -1).sum(axis=1)  # (blocks, runs, 2, n_x)
    bmax = m.reshape(runs, nb, T, 2, N_AGG).max(axis=2)  # (runs, blocks, 2, n_agg)
    return [replicas.run_values(edges, parts[i], episodes[:, i], bmax[i], N_AGG, T) for i in range(runs)]


def simulate(seed, runs, chunk=200):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(0, runs, chunk):
        out += run_stats(process(rng, min(chunk, runs - i), int(WINDOW * T)))
    return out


@pytest.fixture(scope="module")
def experiments():
    """EXPERIMENTS x R replica runs, and the true value of each statistic: its expectation over
    runs of the study's window (what points compared at equal windows differ in), from as many
    independent runs again (error ~ 1/35 of an interval's half-width)."""
    runs = simulate(1, EXPERIMENTS * R)
    other = simulate(2, EXPERIMENTS * R)
    truth = {k: float(np.mean([v[k] for v, _ in other])) for k in CHECKED}
    return runs, truth


def binomial_band(p, n, alpha=1e-3):
    """Two-sided (1 - alpha) band of the fraction of n Bernoulli(p) trials (normal approximation)."""
    h = NormalDist().inv_cdf(1 - alpha / 2) * np.sqrt(p * (1 - p) / n)
    return p - h, p + h


def groups(runs, r=R):
    return [runs[i:i + r] for i in range(0, len(runs) - r + 1, r)]


@pytest.mark.parametrize("name", CHECKED)
def test_replica_intervals_cover_at_the_default_replicas_and_window(experiments, name):
    runs, truth = experiments
    hits = [(iv.lo <= truth[name] <= iv.hi) for iv in (replicas.point_intervals(g)[name] for g in groups(runs))]
    lo, hi = binomial_band(unc.LEVEL, len(hits))
    assert lo <= np.mean(hits) <= hi, (name, np.mean(hits), truth[name], lo, hi)


def test_garwood_on_clustered_episodes_under_covers(experiments):
    """Episodes above 10 come with the slow common mode, in clusters: the Poisson interval of the
    pooled count is too narrow (so the tables use it only where the replicas agree exactly)."""
    runs, truth = experiments
    hits = []
    for g in groups(runs):
        n, e = int(sum(c["rate_gt10"] for _, c in g)), sum(c["_exposure"] for _, c in g)
        iv = unc.poisson_rate_interval(n, e)
        hits.append(iv.lo <= truth["rate_gt10"] <= iv.hi)
    assert np.mean(hits) < binomial_band(unc.LEVEL, len(hits))[0], np.mean(hits)


def test_batch_means_inside_one_run_with_short_batches_under_cover():
    """Batch means of the mean inside one run of the default window, batches of one time block
    (1/gamma_w, shorter than the common mode's integral time): too narrow."""
    rng = np.random.default_rng(3)
    f = process(rng, EXPERIMENTS, int(WINDOW * T))
    runs, steps, nc = f.shape
    sums = f.reshape(runs, steps // T, T * nc).sum(axis=2)
    hits = []
    for s in sums:
        iv = unc.jackknife(lambda t: t[0] / t[1], np.column_stack([s, np.full(s.size, T * nc)]))
        hits.append(iv.lo <= 0.0 <= iv.hi)  # the process has mean 0 (symmetric spikes)
    assert np.mean(hits) < binomial_band(unc.LEVEL, len(hits))[0], np.mean(hits)
