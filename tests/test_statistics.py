"""F_n* statistics pooled at every step (solver/stats/contact_statistics.py) and their path into the file: the
histogram counts every contact at every step after the spin-up, first passages and upcrossings
are exact, and a spike shorter than the output interval reaches the trace (the seed's Fig. 5)."""
import numpy as np
import pytest
import xarray as xr

from solver.case import schema as case_mod
from solver.case import settings as settings_mod
from solver.run import loop as run_mod
from solver.stats import contact_statistics as statistics


def test_pooled_statistics_of_known_series():
    thresholds = [5.0, 10.0, 20.0]
    st = statistics.ContactStatistics(np.array([0, 0, 1]), 2, thresholds, block_steps=2, n_blocks=3)
    series = np.array([[0.0, -1.0, 2.0],
                       [6.0, -12.0, 2.0],    # contact 0 crosses 5; contact 1 reaches -12 (compressive)
                       [11.0, -4.0, 2.0],    # contact 0 crosses 10
                       [4.0, -11.0, 25.0],   # contact 1 crosses -10 again, contact 2 jumps past 20
                       [7.0, -3.0, 1.0]])    # contact 0 crosses 5 a second time
    window_collisions = [0, 2, 2, 3, 7]  # cumulative, after each step
    for i, row in enumerate(series):
        st.add(row, 0.1 * i, window_collisions[i])
    assert st.counts.sum() == series.size and st.steps == 5
    # the time blocks (steps 0-1, 2-3, 4) sum to the pooled values
    np.testing.assert_array_equal(st.block_counts.sum(axis=0), st.counts)
    np.testing.assert_array_equal(st.block_n_steps, [2, 2, 1])
    np.testing.assert_array_equal(st.block_collisions, [2, 1, 4])
    for b, rows in enumerate((series[:2], series[2:4], series[4:])):
        np.testing.assert_array_equal(st.block_counts[b], np.histogram(rows.ravel(), statistics.FN_EDGES)[0])
        np.testing.assert_allclose(st.block_moments[b], [rows.size, rows.sum(), (rows ** 2).sum(), rows.min(), rows.max()])
    np.testing.assert_allclose(st.block_moments[:, :3].sum(axis=0), st.moments[:3])
    short = statistics.ContactStatistics(np.array([0, 0, 1]), 2, thresholds, block_steps=2, n_blocks=2)
    for row in series[:4]:
        short.add(row, 0.0)
    with pytest.raises(IndexError, match="past its 2 blocks"):
        short.add(series[4], 0.0)
    assert st.moments[0] == series.size
    np.testing.assert_allclose(st.moments[1:3], [series.sum(), (series ** 2).sum()])
    assert st.moments[3] == -12.0 and st.moments[4] == 25.0
    edges = statistics.FN_EDGES
    np.testing.assert_array_equal(st.counts, np.histogram(series.ravel(), edges)[0])
    ten, comp = st.first[0], st.first[1]
    np.testing.assert_allclose(ten[:, 0], [0.1, 0.2, np.nan])      # agglomerate 0: contacts 0, 1
    np.testing.assert_allclose(ten[:, 1], [0.3, 0.3, 0.3])         # agglomerate 1: contact 2 at step 3
    np.testing.assert_allclose(comp[:, 0], [0.1, 0.1, np.nan])
    assert np.isnan(comp[:, 1]).all()
    np.testing.assert_array_equal(st.crossings[0][:, 0], [2, 1, 0])
    np.testing.assert_array_equal(st.crossings[1][:, 0], [2, 2, 0])  # -1 -> -12 and -4 -> -11
    np.testing.assert_array_equal(st.crossings[0][:, 1], [1, 1, 1])
    state = st.get_state()
    other = statistics.ContactStatistics(np.array([0, 0, 1]), 2, thresholds, block_steps=2, n_blocks=3)
    other.set_state(state)
    for k, v in state.items():
        np.testing.assert_array_equal(other.get_state()[k], v, err_msg=k)


def test_exceedance_episodes_are_declustered_and_block_maxima_kept():
    """Episodes of one agglomerate above x count once per run of steps above x, also across a dip
    below x shorter than EPISODE_GAP (one collision) and over two contacts above x at once; a dip
    longer than the gap starts a new episode. Steps every 0.02/gamma_w, blocks of 10 steps."""
    dt, n = 0.02, 20
    fn = np.zeros((n, 3))  # contacts 0, 1 of agglomerate 0; contact 2 of agglomerate 1
    fn[0:3, 0] = 12.0      # episode 1 of agglomerate 0 above 10 (steps 0-2) ...
    fn[1, 1] = 25.0        # ... with its second contact above 20 at the same time: one episode, not two
    fn[6, 0] = 11.0        # back above 10 after 3 steps (0.06 < gap 0.1): the same episode
    fn[17, 0] = 21.0       # after 10 steps below (0.2 > gap): a new episode above 10 and above 20
    fn[4, 2] = -35.0       # agglomerate 1: one compressive episode above 10, 20 and 30
    fn[5, 2] = -12.0       # the same episode above 10
    fn[15, 2] = 150.0      # and one tensile spike far out
    gap_steps = statistics.EPISODE_GAP / dt
    assert 3 < gap_steps < 10
    st = statistics.ContactStatistics(np.array([0, 0, 1]), 2, [5.0], block_steps=10, n_blocks=2)
    for i, row in enumerate(fn):
        st.add(row, dt * (i + 1))
    x = list(statistics.EPISODE_X)
    i10, i20, i30 = x.index(10.0), x.index(20.0), x.index(30.0)
    ep = st.block_episodes  # (block, side, x)
    assert ep[:, 0, i10].tolist() == [1, 2] and ep[:, 0, i20].tolist() == [1, 2]  # block 1: agglomerates 0 and 1
    assert ep[:, 1, i10].tolist() == [1, 0] and ep[:, 1, i30].tolist() == [1, 0]
    assert ep[:, 0, x.index(80.0)].tolist() == [0, 1] and ep.sum(axis=0)[1, x.index(40.0)] == 0
    bm = st.block_agg_max  # (block, side, agglomerate)
    np.testing.assert_array_equal(bm[:, 0, 0], [25.0, 21.0])
    np.testing.assert_array_equal(bm[:, 0, 1], [0.0, 150.0])
    np.testing.assert_array_equal(bm[:, 1, 1], [35.0, 0.0])
    names = {v[0]: v for v in st.variables()}
    np.testing.assert_array_equal(names["episodes_block_tensile"][2], ep[:, 0, :])
    np.testing.assert_array_equal(names["Fn_star_block_agg_max_compressive"][2], bm[:, 1, :])
    assert names["episodes_block_tensile"][1] == ("block", "episode_threshold")
    np.testing.assert_array_equal(names["episode_threshold"][2], x)
    # the declustering state survives a checkpoint: resumed half way, the same counts
    half = statistics.ContactStatistics(np.array([0, 0, 1]), 2, [5.0], block_steps=10, n_blocks=2)
    for i, row in enumerate(fn[:5]):
        half.add(row, dt * (i + 1))
    resumed = statistics.ContactStatistics(np.array([0, 0, 1]), 2, [5.0], block_steps=10, n_blocks=2)
    resumed.set_state(half.get_state())
    for i, row in enumerate(fn[5:], start=5):
        resumed.add(row, dt * (i + 1))
    np.testing.assert_array_equal(resumed.block_episodes, st.block_episodes)
    np.testing.assert_array_equal(resumed.block_agg_max, st.block_agg_max)


def test_values_outside_the_bins_are_counted_at_the_ends():
    st = statistics.ContactStatistics(np.array([0, 0]), 1, [1.0])
    st.add(np.array([-1e4, 1e4]), 0.0)
    assert st.counts[0] == 1 and st.counts[-1] == 1
    assert st.moments[3] == -1e4 and st.moments[4] == 1e4


TINY = {"agglomerate": "doublet", "phi": 0.04, "resolution": {"a": 2, "steps_per_shear_time": 300},
        "ibm": {"calibrated": False}, "time": {"spinup": 0.1, "stats": 0.2},
        "sampling": {"every": 0.1, "trace_agglomerates": 2, "trace_every": 1}, "precision": "float64", "seed": 3,
        "statistics": {"block": 0.05}}


def test_every_step_pooled_and_a_short_spike_traced(tmp_path):
    case = settings_mod.from_case(TINY)
    out = tmp_path / "spike.nc"
    cr = run_mod.CaseRun(case, str(out))
    n_spinup, n_total, every = cr.n_spinup, cr.n_total, cr.sample_every
    spike_steps = {n_spinup + every + 3, n_spinup + every + 4, n_spinup + every + 5}  # between two samples
    assert not any(s % every == 0 for s in spike_steps)
    original = cr.contact_forces

    def with_spike():
        Fn, Fv, Tv, res = original()
        if cr.fluid.time in spike_steps:
            Fn = Fn.copy()
            Fn[0] = 150.0
        return Fn, Fv, Tv, res

    cr.contact_forces = with_spike
    assert cr.run() == "complete"
    ds = xr.open_dataset(out)
    nc = ds.sizes["contact"]
    steps = n_total - n_spinup
    assert ds.attrs["stats_steps"] == steps
    assert int(ds.Fn_star_pooled_count) == steps * nc == int(ds.Fn_star_counts.sum())
    assert float(ds.Fn_star_pooled_max) == 150.0
    # the time blocks of 0.05 / gamma_w (15 steps) in the file sum to the pooled values
    assert ds.sizes["block"] == -(-steps // 15) and ds.block_steps.values.tolist()[:-1] == [15] * (ds.sizes["block"] - 1)
    assert int(ds.block_steps.sum()) == steps
    np.testing.assert_array_equal(ds.Fn_star_block_counts.sum("block").values, ds.Fn_star_counts.values)
    assert int(ds.Fn_star_block_count.sum()) == int(ds.Fn_star_pooled_count)
    np.testing.assert_allclose(float(ds.Fn_star_block_sum.sum()), float(ds.Fn_star_pooled_sum), rtol=1e-12)
    np.testing.assert_allclose(float(ds.Fn_star_block_sum_sq.sum()), float(ds.Fn_star_pooled_sum_sq), rtol=1e-12)
    assert float(ds.Fn_star_block_max.max()) == 150.0 and float(ds.Fn_star_block_min.min()) == float(ds.Fn_star_pooled_min)
    assert int(ds.collisions_block.sum()) == int(ds.collisions_stats)
    np.testing.assert_allclose(ds.block.values, (n_spinup + 15 * np.arange(ds.sizes["block"])) / cr.T)
    for v in ("block", "block_steps", "Fn_star_block_counts", "Fn_star_block_sum", "collisions_block"):
        assert ds[v].attrs["units"] == "1" and ds[v].attrs["long_name"], v
    # the samples miss the spike; the trace (every step, whole run) holds all three of its steps
    assert float(ds.Fn_star.max()) < 150.0
    assert ds.sizes["trace_time"] == n_total and 0 in ds.trace_contact.values
    tr = ds.trace_Fn_star.sel(trace_contact=0).values
    hit = np.flatnonzero(tr == 150.0) + 1  # trace record k is step k + 1
    assert set(hit) == spike_steps
    # the trace agrees with the samples where both exist
    steps_sampled = ds.step.values[1:]
    np.testing.assert_array_equal(ds.trace_Fn_star.values[steps_sampled - 1][:, :1][:, 0] == 150.0, False)
    np.testing.assert_allclose(ds.trace_Fn_star.values[steps_sampled - 1],
                               ds.Fn_star.values[1:][:, ds.trace_contact.values], rtol=1e-6)
    first = ds.first_passage_tensile.sel(threshold=100.0, method="nearest").values
    assert first[int(ds.contact_agglomerate[0])] == min(spike_steps) / cr.T
    assert not (tmp_path / "spike.nc.ckpt.npz").exists()  # a finished case leaves no checkpoint


def test_the_block_key_is_checked():
    for bad in (0, -1.0, "long"):
        with pytest.raises(case_mod.CaseError, match=r"statistics\.block.*(> 0|number)"):
            case_mod.validate({**TINY, "statistics": {"block": bad}})
    assert case_mod.validate({k: v for k, v in TINY.items() if k != "statistics"})["statistics"]["block"] == 1.0
