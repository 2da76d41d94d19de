"""One case end to end through the CLI: the netCDF contents, kill and resume, bad case files,
failure handling."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
import yaml

from solver import case as case_mod
from solver import run as run_mod

TINY = {"agglomerate": "doublet", "phi": 0.04, "resolution": {"a": 2, "steps_per_shear_time": 300},
        "ibm": {"calibrated": False}, "time": {"spinup": 0.2, "stats": 0.3},
        "sampling": {"every": 0.05, "snapshots": [0.5]}, "precision": "float64",
        "checkpoint": {"wall_interval": 0.5}, "seed": 3}


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "solver", *args], cwd=cwd, capture_output=True, text=True, env=env)


def _write(path, spec):
    path.write_text(yaml.safe_dump(spec))
    return path


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    path = _write(d / "case.yaml", TINY)
    out = d / "full.nc"
    r = _cli("run", str(path), "--out", str(out), "--threads", "1", cwd=d)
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
    # the histogram holds the samples after the spin-up only
    after = ds.t_star.values > ds.attrs["spinup_end_t_star"] + 1e-9
    assert int(ds.Fn_star_counts.sum()) == after.sum() * ds.sizes["contact"]
    for a in ("spinup_end_t_star", "code_version", "wall_time_s", "mlups", "nu", "f0", "H", "L", "a_input",
              "case.agglomerate", "case.phi", "n_agglomerates", "phi_achieved"):
        assert a in ds.attrs, a
    assert ds.attrs["status"] == "complete"


def test_kill_and_resume_gives_the_uninterrupted_result(tiny_run):
    d, path, full = tiny_run
    out = d / "killed.nc"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "solver", "run", str(path), "--out", str(out), "--threads", "1"],
                            cwd=d, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = f"{out}.ckpt.npz"
    t0 = time.time()
    while not (os.path.exists(ckpt) and os.path.exists(out)) and time.time() - t0 < 120:
        time.sleep(0.05)
    time.sleep(0.3)
    killed = proc.poll() is None
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    if killed:  # what was written stays readable
        with xr.open_dataset(out) as ds:
            assert ds.attrs["status"] in ("running", "complete")
    r = _cli("run", str(path), "--out", str(out), "--threads", "1", "--resume", cwd=d)
    assert r.returncode == 0, r.stderr
    a, b = xr.open_dataset(full), xr.open_dataset(out)
    for v in a.data_vars:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
    with np.load(f"{full}.ckpt.npz") as za, np.load(ckpt) as zb:
        assert np.array_equal(za["f"], zb["f"])
        assert np.array_equal(za["susp__x"], zb["susp__x"]) and np.array_equal(za["susp__L"], zb["susp__L"])


@pytest.mark.parametrize("change,words", [
    ({"agglomerat": "doublet"}, ["agglomerat", "allowed keys"]),
    ({"phi": -0.1}, ["phi", ">= 0"]),
    ({"phi": 0.29, "agglomerate": "quadruplet", "resolution": {"a": 2, "steps_per_shear_time": 300}},
     ["too large to place"]),
    ({"agglomerate": "pentuplet"}, ["agglomerate", "quadruplet"]),
    ({"h_over_H": 0.1, "resolution": {"a": 0.2, "steps_per_shear_time": 300}}, ["h_over_H", "raise resolution.a"]),
])
def test_bad_case_files_are_refused_before_compute(tmp_path, change, words):
    spec = {**TINY, **change}
    path = _write(tmp_path / "bad.yaml", spec)
    out = tmp_path / "out.nc"
    r = _cli("run", str(path), "--out", str(out), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    for w in words:
        assert w in r.stderr
    assert not out.exists() and not os.path.exists(f"{out}.ckpt.npz")


def test_instability_stops_with_a_clear_message_and_readable_output(tmp_path):
    case = case_mod.validate({**TINY, "time": {"spinup": 0.0, "stats": 0.2}})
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
