"""Synthetic result files following the netCDF contract of a particle-laden case (docs), so the
table, breakage and figure scripts are tested without running the solver."""
from dataclasses import dataclass, replace

import numpy as np
import xarray as xr
import yaml

from solver.stats.contact_statistics import EPISODE_GAP, EPISODE_X

EDGES = np.arange(-200.0, 200.0 + 0.25, 0.5)
THRESHOLDS = 10.0 ** (np.arange(61) / 20.0)
N_PER = {"doublet": 2, "triplet": 3, "quadruplet": 4}
CONTACTS_PER = {"doublet": 1, "triplet": 3, "quadruplet": 6}


def agg_max(fn, per):
    """(steps, 2, n_agg): per step the largest F_n* and -F_n* of each agglomerate's ``per``
    consecutive contacts."""
    g = fn.reshape(fn.shape[0], -1, per)
    return np.stack([g.max(axis=2), (-g).max(axis=2)], axis=1)


def episode_starts(m, T, xs=EPISODE_X, gap=EPISODE_GAP):
    """(steps, ..., n_x, n_agg) whether an exceedance episode starts at a step, from the per-step
    agglomerate maxima ``m`` (steps, ..., n_agg), steps every 1/T: the step is at or above x and
    the last step at or above x lies more than ``gap`` (1/gamma_w) back, or there is none (the
    solver's declustering, ``ContactStatistics``, written with arrays)."""
    xs = np.asarray(xs, dtype=float)
    above = m[..., None, :] >= xs[:, None]
    n = m.shape[0]
    step = np.arange(n).reshape((n,) + (1,) * (above.ndim - 1))
    last = np.maximum.accumulate(np.where(above, step, -(10 ** 9)), axis=0)
    before = np.concatenate([np.full_like(last[:1], -(10 ** 9)), last[:-1]], axis=0)
    return above & ((step - before) / T > gap)


def blocks(fn, block_steps, collisions, rng, per=1):
    """The time-block variables of the per-step F_n* ``fn`` (steps, contacts): blocks of
    ``block_steps`` steps, ``collisions`` shared out at random."""
    n_blocks = -(-fn.shape[0] // block_steps)
    m = agg_max(fn, per)
    starts = episode_starts(m, block_steps).sum(axis=-1)  # (steps, 2, n_x); blocks of 1/gamma_w
    ep = np.array([starts[i * block_steps:(i + 1) * block_steps].sum(axis=0) for i in range(n_blocks)])
    bmax = np.array([m[i * block_steps:(i + 1) * block_steps].max(axis=0) for i in range(n_blocks)])
    per = [fn[i * block_steps:(i + 1) * block_steps] for i in range(n_blocks)]
    return dict(
        episode_threshold=("episode_threshold", np.asarray(EPISODE_X)),
        episodes_block_tensile=(("block", "episode_threshold"), ep[:, 0]),
        episodes_block_compressive=(("block", "episode_threshold"), ep[:, 1]),
        Fn_star_block_agg_max_tensile=(("block", "agglomerate"), bmax[:, 0]),
        Fn_star_block_agg_max_compressive=(("block", "agglomerate"), bmax[:, 1]),
        block=("block", np.arange(n_blocks, dtype=float)),
        block_steps=("block", np.array([p.shape[0] for p in per])),
        Fn_star_block_counts=(("block", "Fn_star_bin"),
                              np.array([np.histogram(np.clip(p, EDGES[0], EDGES[-1]), EDGES)[0] for p in per])),
        Fn_star_block_count=("block", np.array([p.size for p in per])),
        Fn_star_block_sum=("block", np.array([p.sum() for p in per])),
        Fn_star_block_sum_sq=("block", np.array([(p ** 2).sum() for p in per])),
        Fn_star_block_min=("block", np.array([p.min() for p in per])),
        Fn_star_block_max=("block", np.array([p.max() for p in per])),
        collisions_block=("block", np.bincount(rng.integers(0, n_blocks, collisions), minlength=n_blocks)),
    )


@dataclass(frozen=True)
class Synthetic:
    """The settings of one synthetic case: its point, agglomerate count, the law of F_n* (``tail``
    gaussian | laplace, scale ``width``, mean 1), spin-up and window (1/gamma_w), steps per
    1/gamma_w ``T``, channel height ``H``, seed, the log-normal modulation of each time block's
    scale (``block_noise``) and the sampling interval ``every``."""

    agglomerate: str = "quadruplet"
    phi: float = 0.062
    h_over_H: float = 0.0
    n_agg: int = 10
    width: float = 5.0
    tail: str = "gaussian"
    spinup: float = 1.0
    stats: float = 20.0
    T: int = 50
    H: int = 12
    seed: int = 0
    block_noise: float = 0.0
    every: float = 0.05


def dataset(**over):
    """One case of the ``Synthetic`` settings with the fields ``over`` changed: F_n* drawn from a
    Gaussian or Laplace law of scale ``width`` (mean 1) at every step, the scale of each time block
    of 1/gamma_w multiplied by exp(``block_noise`` N(0, 1)) (a slow modulation: noise between
    blocks); samples every ``every``."""
    s = replace(Synthetic(), **over)
    agglomerate, phi, h_over_H, n_agg, width, tail = s.agglomerate, s.phi, s.h_over_H, s.n_agg, s.width, s.tail
    spinup, stats, T, H, seed, block_noise, every = s.spinup, s.stats, s.T, s.H, s.seed, s.block_noise, s.every
    rng = np.random.default_rng(seed)
    nc = CONTACTS_PER[agglomerate] * n_agg
    ns = N_PER[agglomerate] * n_agg
    steps = int(stats * T)
    draw = rng.normal if tail == "gaussian" else rng.laplace
    scale = width * np.repeat(np.exp(block_noise * rng.normal(size=-(-steps // T))), T)[:steps, None]
    fn = 1.0 + draw(0.0, 1.0, size=(steps, nc)) * scale
    counts = np.histogram(np.clip(fn, EDGES[0], EDGES[-1]), EDGES)[0].astype(np.int64)
    t_win = spinup + np.arange(1, steps + 1) / T
    # first passage: first step at which any contact of an agglomerate reaches the threshold
    agg_of = np.repeat(np.arange(n_agg), CONTACTS_PER[agglomerate])
    fp = {}
    for mode, sign in (("tensile", 1.0), ("compressive", -1.0)):
        out = np.full((THRESHOLDS.size, n_agg), np.nan)
        for k in range(n_agg):
            peak = (sign * fn[:, agg_of == k]).max(axis=1)
            for i, thr in enumerate(THRESHOLDS):
                hit = np.nonzero(peak >= thr)[0]
                if hit.size:
                    out[i, k] = t_win[hit[0]]
        fp[mode] = out
    n_time = int(round((spinup + stats) / every)) + 1
    t_star = np.linspace(0.0, spinup + stats, n_time)
    nx, nz = 2 * H, H
    x = np.arange(nx) + 0.5
    z = np.arange(nz) + 0.5
    profile = (z * (H - z) / H**2)[None, :, None] * np.ones((1, 1, nx))
    vel = np.concatenate([profile, 0.01 * profile, 0.02 * profile], axis=0)[None] * 0.05
    rate = np.abs(np.gradient(vel[0, 0], axis=0))[None]
    spheres = np.column_stack([rng.uniform(0, nx, ns), rng.uniform(0, H, ns), rng.uniform(2, H - 2, ns)])[None]
    trace_t = np.arange(int((spinup + stats) * T) + 1) / T
    case = dict(agglomerate=agglomerate, phi=phi, h_over_H=h_over_H, time=dict(spinup=spinup, stats=stats),
                statistics=dict(block=1.0), seed=seed)
    ds = xr.Dataset(
        dict(
            t_star=("time", t_star),
            Fn_star=(("time", "contact"), rng.normal(1.0, width, (n_time, nc)).astype(np.float32)),
            collisions=("time", np.arange(n_time)),
            contact_agglomerate=("contact", agg_of),
            Fn_star_counts=("Fn_star_bin", counts),
            Fn_star_bin=("Fn_star_bin", 0.5 * (EDGES[1:] + EDGES[:-1])),
            Fn_star_bin_edges=("Fn_star_edge", EDGES),
            Fn_star_pooled_count=fn.size, Fn_star_pooled_sum=float(fn.sum()),
            Fn_star_pooled_sum_sq=float((fn**2).sum()), Fn_star_pooled_min=float(fn.min()),
            Fn_star_pooled_max=float(fn.max()), collisions_stats=7,
            threshold=("threshold", THRESHOLDS),
            first_passage_tensile=(("threshold", "agglomerate"), fp["tensile"]),
            first_passage_compressive=(("threshold", "agglomerate"), fp["compressive"]),
            trace_t_star=("trace_time", trace_t),
            trace_Fn_star=(("trace_time", "trace_contact"),
                           (1.0 + width * np.sin(np.outer(trace_t, np.arange(1, CONTACTS_PER[agglomerate] + 1)))).astype(np.float32)),
            trace_contact=("trace_contact", np.arange(CONTACTS_PER[agglomerate])),
            snapshot_t_star=("snapshot", [spinup + stats]),
            snapshot_velocity=(("snapshot", "vec", "z", "x"), vel),
            snapshot_deformation_rate=(("snapshot", "z", "x"), rate),
            snapshot_sphere_position=(("snapshot", "sphere", "vec"), spheres),
            **blocks(fn, T, 7, rng, CONTACTS_PER[agglomerate]),
        ),
        coords=dict(x=("x", x), z=("z", z)),
        attrs=dict(Conventions="CF-1.8", scene="channel", status="complete", case_yaml=yaml.safe_dump(case),
                   case_agglomerate=agglomerate, case_phi=phi, case_h_over_H=h_over_H, case_seed=seed, case_time_spinup=spinup,
                   case_statistics_block=1.0,
                   a=2.0, H=float(H), L=float(nx), steps_per_shear_time=float(T), spinup_end_t_star=spinup,
                   n_agglomerates=n_agg, phi_achieved=phi * 0.97, wall_time_s=12.5, mlups=3.2,
                   stats_steps=steps, stats_t_star=stats),
    )
    return ds


def write(path, **kw):
    dataset(**kw).to_netcdf(path)
    return path
