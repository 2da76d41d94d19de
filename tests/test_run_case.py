"""One case end to end: the netCDF contents through the CLI, stop and resume (in process, and a
real SIGKILL of the CLI), failure handling. Bad case files: tests/test_units_case_cli.py."""
import copy
import io
import os
import signal
import time

import numpy as np
import pytest
import xarray as xr

from solver.case import settings as settings_mod
from solver.run import loop as run_mod

TINY = {"agglomerate": "doublet", "phi": 0.04, "resolution": {"a": 2, "steps_per_shear_time": 300},
        "ibm": {"calibrated": False}, "time": {"spinup": 0.2, "stats": 0.3},
        "sampling": {"every": 0.05, "snapshots": [0.5]}, "precision": "float64",
        "checkpoint": {"wall_interval": 0.5, "keep": True}, "seed": 3, "statistics": {"block": 0.1}}
#: TINY with a checkpoint (and a netCDF write) at every sample, for the kill test
TINY_CKPT_ALWAYS = {**TINY, "checkpoint": {"wall_interval": 1e-6, "keep": True}}
#: TINY: 150 steps (spin-up 60), a sample every 15 steps, 11 samples, 3 time blocks of 30 steps
N_TOTAL, N_SPINUP, EVERY = 150, 60, 15
#: steps before the stop: past the spin-up and between two samples, inside the first time block,
#: so that the histogram, the blocks, the series and the particle state all cross the checkpoint
STOP_AFTER = 70


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, cli, write_case):
    """TINY run uninterrupted through the CLI."""
    d = tmp_path_factory.mktemp("tiny")
    path = write_case(d / "case.yaml", TINY)
    out = d / "full.nc"
    r = cli("run", path, "--out", out, "--threads", "1", cwd=d)
    assert r.returncode == 0, r.stderr
    return d, path, out


def test_tiny_case_netcdf(tiny_run):
    d, path, out = tiny_run
    ds = xr.open_dataset(out)
    n_agg = ds.sizes["agglomerate"]
    assert n_agg >= 2 and ds.sizes["contact"] == n_agg and ds.sizes["sphere"] == 2 * n_agg
    assert ds.sizes["vec"] == 3 and ds.sizes["time"] == 11
    for v in ("t_star", "Fn_star", "contact_force_star", "contact_torque_star", "contact_agglomerate",
              "agglomerate_position", "agglomerate_velocity", "agglomerate_angular_velocity",
              "agglomerate_orientation", "sphere_hydrodynamic_force", "u_bulk", "mach_max", "mass",
              "kinetic_energy_solids", "collisions", "max_overlap_over_a", "snapshot_velocity",
              "snapshot_deformation_rate"):
        assert v in ds, v
    for v in list(ds.data_vars) + list(ds.coords):
        assert ds[v].attrs.get("units") is not None and ds[v].attrs.get("long_name"), v
    assert np.all(np.isfinite(ds.Fn_star)) and float(np.abs(ds.Fn_star[-1]).max()) > 0
    assert float(ds.contact_residual.max()) < 1e-9
    # the histogram holds every contact at every step after the spin-up (0.3 / gamma at 300 steps)
    assert ds.attrs["stats_steps"] == 90
    assert int(ds.Fn_star_counts.sum()) == 90 * ds.sizes["contact"] == int(ds.Fn_star_pooled_count)
    # three time blocks of 0.1 / gamma_w (30 steps) that sum to the pooled values
    assert ds.block_steps.values.tolist() == [30, 30, 30]
    np.testing.assert_array_equal(ds.Fn_star_block_counts.sum("block").values, ds.Fn_star_counts.values)
    assert int(ds.Fn_star_block_count.sum()) == int(ds.Fn_star_pooled_count)
    assert int(ds.collisions_block.sum()) == int(ds.collisions_stats)
    for a in ("spinup_end_t_star", "code_version", "wall_time_s", "mlups", "nu", "f0", "H", "L", "a_input",
              "case_agglomerate", "case_phi", "n_agglomerates", "phi_achieved"):
        assert a in ds.attrs, a
    assert ds.attrs["status"] == "complete"


def _assert_same_run(full, out):
    """Every data variable of the netCDF ``out`` and the fluid and particle state of its final
    checkpoint are bitwise those of the run ``full``."""
    with xr.open_dataset(full) as a, xr.open_dataset(out) as b:
        assert b.attrs["status"] == "complete"
        assert sorted(a.data_vars) == sorted(b.data_vars)
        for v in a.data_vars:
            np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
    with np.load(f"{full}.ckpt.npz") as za, np.load(f"{out}.ckpt.npz") as zb:
        assert int(za["time"]) == int(zb["time"]) == N_TOTAL
        for k in ("f", "susp__x", "susp__v", "susp__q", "susp__L", "stats__counts", "stats__block_counts",
                  "stats__block_moments", "stats__block_collisions", "stats__collisions"):
            assert np.array_equal(za[k], zb[k]), k


def test_stop_and_resume_gives_the_uninterrupted_result(tiny_run, tmp_path):
    """``CaseRun.run(stop_after_steps=...)`` stops part way (status, checkpoint, shorter time axis);
    a new ``CaseRun`` resumed from the checkpoint ends bitwise where the uninterrupted run does."""
    _, _, full = tiny_run
    out = str(tmp_path / "stopped.nc")
    first = run_mod.CaseRun(settings_mod.from_case(copy.deepcopy(TINY)), out)
    assert (first.n_total, first.n_spinup, first.sample_every) == (N_TOTAL, N_SPINUP, EVERY)
    assert first.run(stop_after_steps=STOP_AFTER) == "interrupted"
    assert os.path.exists(f"{out}.ckpt.npz")
    with np.load(f"{out}.ckpt.npz") as z:
        assert int(z["time"]) == STOP_AFTER
    with xr.open_dataset(out) as ds, xr.open_dataset(full) as ref:
        assert ds.attrs["status"] == "interrupted"
        n = STOP_AFTER // EVERY + 1  # samples at steps 0, 15, ..., 60
        assert ds.sizes["time"] == n < ref.sizes["time"]
        np.testing.assert_array_equal(ds.step.values, ref.step.values[:n])
    second = run_mod.CaseRun(settings_mod.from_case(copy.deepcopy(TINY)), out)
    assert second.run(resume=True) == "complete"
    assert second._t_start == STOP_AFTER  # it went on from the checkpoint, not from step 0
    _assert_same_run(full, out)


def test_sigkill_of_the_cli_then_resume_gives_the_uninterrupted_result(tiny_run, tmp_path, cli, cli_popen,
                                                                       write_case):
    """A real SIGKILL, sent as soon as the first checkpoint and netCDF file are on disk (both are
    written atomically, here at every sample): the run has not finished then (the test fails if
    it has), what it wrote is readable, and ``--resume`` completes it bitwise."""
    _, _, full = tiny_run
    path = write_case(tmp_path / "case.yaml", TINY_CKPT_ALWAYS)
    out = tmp_path / "killed.nc"
    ckpt = f"{out}.ckpt.npz"
    proc = cli_popen("run", path, "--out", out, "--threads", "1", cwd=tmp_path)
    try:
        while not (os.path.exists(ckpt) and out.exists()):  # waits for the files, not for a time
            assert proc.poll() is None, f"the run ended (rc {proc.returncode}) before its first checkpoint"
            time.sleep(0.005)
        assert proc.poll() is None, "the run finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "running"  # killed part way
        assert 1 <= ds.sizes["time"] < N_TOTAL // EVERY + 1
    with np.load(ckpt) as z:
        assert 0 < int(z["time"]) < N_TOTAL
    r = cli("run", path, "--out", out, "--threads", "1", "--resume", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "resumed from" in r.stderr
    _assert_same_run(full, out)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_writes_a_checkpoint_and_resume_gives_the_uninterrupted_result(tiny_run, tmp_path, cli,
                                                                                   cli_popen, write_case, sig):
    """SIGTERM (a scheduler's time limit, Snakemake stopping its jobs) or SIGINT (Ctrl-C), sent once
    the time loop has written its first checkpoint: the run ends after the current step with a new
    checkpoint at that step, the output closed and marked ``interrupted by SIG...``, exit code 128
    + the signal's number (a failed job for a workflow); ``--resume`` completes it bitwise."""
    _, _, full = tiny_run
    path = write_case(tmp_path / "case.yaml", TINY_CKPT_ALWAYS)
    out = tmp_path / "stopped.nc"
    ckpt = f"{out}.ckpt.npz"
    proc = cli_popen("run", path, "--out", out, "--threads", "1", cwd=tmp_path, capture=True)
    try:
        while not (os.path.exists(ckpt) and out.exists()):
            assert proc.poll() is None, f"the run ended (rc {proc.returncode}) before its first checkpoint"
            time.sleep(0.005)
        assert proc.poll() is None, "the run finished before it could be stopped"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + int(sig), err
    assert f"interrupted by {name}" in err and "--resume" in err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == f"interrupted by {name}"
        stopped_samples = ds.sizes["time"]
    with np.load(ckpt) as z:
        stopped_at = int(z["time"])
    assert 0 < stopped_at < N_TOTAL and 1 <= stopped_samples <= stopped_at // EVERY + 1
    r = cli("run", path, "--out", out, "--threads", "1", "--resume", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"resumed from {ckpt}" in r.stderr and f"at step {stopped_at}" in r.stderr
    _assert_same_run(full, out)


def test_the_signal_handlers_are_restored_after_a_run(tiny_run, tmp_path):
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    out = str(tmp_path / "x.nc")
    assert run_mod.CaseRun(settings_mod.from_case(copy.deepcopy(TINY)), out).run(stop_after_steps=5) == "interrupted"
    assert {s: signal.getsignal(s) for s in before} == before


def test_an_unreadable_checkpoint_stops_with_a_clear_message_and_leaves_the_output(tmp_path, cli, write_case):
    """A truncated checkpoint (a disk filled, a copy cut short) and one that lacks an array are
    refused by name before anything is written: the message names the checkpoint and what to do,
    and the netCDF keeps every byte it had."""
    out = str(tmp_path / "cut.nc")
    assert run_mod.CaseRun(settings_mod.from_case(copy.deepcopy(TINY)), out).run(stop_after_steps=20) == "interrupted"
    ckpt = f"{out}.ckpt.npz"
    before = open(out, "rb").read()
    whole = open(ckpt, "rb").read()
    with open(ckpt, "wb") as fh:
        fh.write(whole[: len(whole) // 2])
    path = write_case(tmp_path / "case.yaml", TINY)
    r = cli("run", path, "--out", out, "--threads", "1", "--resume", cwd=tmp_path)
    assert r.returncode == 3 and "Traceback" not in r.stderr, r.stderr
    assert f"checkpoint {ckpt} cannot be read" in r.stderr and "remove it to start the case over" in r.stderr
    assert open(out, "rb").read() == before
    with np.load(io.BytesIO(whole)) as z:
        np.savez(ckpt, **{k: z[k] for k in z.files if k != "susp__x"})
    with pytest.raises(run_mod.SimulationError, match=r"checkpoint .* is incomplete \(KeyError"):
        run_mod.CaseRun(settings_mod.from_case(copy.deepcopy(TINY)), out).run(resume=True)
    assert open(out, "rb").read() == before


def test_instability_stops_with_a_clear_message_and_readable_output(tmp_path):
    case = settings_mod.from_case({**TINY, "time": {"spinup": 0.0, "stats": 0.2}})
    out = str(tmp_path / "nan.nc")
    run = run_mod.CaseRun(case, out)
    step = run.advance

    def poisoned():
        step()
        if run.fluid.time == 40:
            run.fluid.f[run.fluid.pop_index(run.fluid.fluid_nodes[123])] = np.nan
    run.advance = poisoned
    with pytest.raises(run_mod.SimulationError, match=r"step \d+ .*(node \(x, y, z\)|agglomerate \d+)"):
        run.run()
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"].startswith("failed: ")
        assert ds.sizes["time"] >= 1
