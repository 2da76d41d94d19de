"""Units, case validation and the command line (single-phase channel)."""
import os
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
import yaml

from solver import case
from solver import units
from solver.units import UnitsError


def test_paper_setting():
    u = units.channel_units(Re_w=2.6, a=6, steps_per_shear_time=1320)
    assert (u.H, u.L) == (120, 240)
    assert abs(u.nu - 1.614) < 1e-3
    assert abs(u.f0 - 4.08e-5) < 0.01e-5
    assert abs(0.5 * u.H ** 1.5 * u.f0 ** 0.5 / u.nu - 2.6) < 1e-9  # eq. 1
    assert abs(4 * u.H * u.tau_w - u.H ** 2 * u.f0) < 1e-15  # force balance
    assert u.mach_expected < 0.05  # the seed's "never above 0.05"
    assert u.steps_per_shear_time == 1320


def test_mach_target_sets_time_step():
    u = units.channel_units(a=6, mach_target=0.05)
    assert abs(u.mach_expected - 0.05) < 1e-12


@pytest.mark.parametrize("kwargs,field", [
    (dict(a=-1), "resolution.a"),
    (dict(a=0), "resolution.a"),
    (dict(h_over_H=0.5), "h_over_H"),
    (dict(h_over_H=-0.1), "h_over_H"),
    (dict(a=0.5, h_over_H=0.05), "h_over_H"),          # ridge thinner than one node
    (dict(steps_per_shear_time=200), "steps_per_shear_time"),  # Mach over the cap
    (dict(a=6, steps_per_shear_time=1e7), "steps_per_shear_time"),  # nu too small
    (dict(L_over_H=0), "L_over_H"),
    (dict(Re_w=0), "Re_w"),
])
def test_bad_units_name_the_field(kwargs, field):
    with pytest.raises(UnitsError, match=field) as err:
        units.channel_units(**kwargs)
    assert "allowed" in str(err.value)


@pytest.mark.parametrize("raw,words", [
    ({"phii": 0.1}, ["phii", "allowed keys"]),
    ({"phi": -0.1}, ["phi", "minimum", ">= 0"]),
    ({"agglomerate": "pentuplet"}, ["agglomerate", "doublet"]),
    ({"resolution": {"a": 6, "stpes": 1}}, ["resolution.stpes"]),
    ({"precision": "float16"}, ["precision", "float32"]),
    ({"time": {"spinup": -1}}, ["time.spinup"]),
    ({"h_over_H": 0.1, "resolution": {"a": 0.2}}, ["h_over_H", "raise resolution.a"]),
])
def test_bad_case_names_the_key(raw, words):
    with pytest.raises(case.CaseError) as err:
        case.validate(raw)
    for w in words:
        assert w in str(err.value)


def test_defaults_are_the_seed_values():
    c = case.validate({})
    assert c["Re_w"] == 2.6 and c["a_over_H"] == 0.05 and c["density_ratio"] == 2.5
    assert c["resolution"] == {"a": 6, "steps_per_shear_time": 1320, "mach": None}
    assert c["time"] == {"spinup": 50, "stats": 150} and c["w_over_L"] == 0.1 and c["L_over_H"] == 2.0


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "solver", *args], cwd=cwd, capture_output=True, text=True, env=env)


@pytest.fixture(scope="module")
def tiny_case(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    spec = {"agglomerate": "none", "h_over_H": 0.2, "resolution": {"a": 1.2, "steps_per_shear_time": 400},
            "time": {"spinup": 0.5, "stats": 1.0}, "sampling": {"every": 0.25, "snapshots": [1.0]},
            "precision": "float64"}
    path = d / "case.yaml"
    path.write_text(yaml.safe_dump(spec))
    return d, path


def test_cli_units(tiny_case):
    d, path = tiny_case
    r = _cli("units", str(path), cwd=d)
    assert r.returncode == 0, r.stderr
    assert "nu = mu" in r.stdout and "f0" in r.stdout and "run length" in r.stdout


def test_cli_run_writes_self_describing_netcdf(tiny_case):
    d, path = tiny_case
    out = d / "out.nc"
    r = _cli("run", str(path), "--out", str(out), "--threads", "1", cwd=d)
    assert r.returncode == 0, r.stderr
    assert "nu = mu" in r.stderr  # the conversion table is printed with the run
    ds = xr.open_dataset(out)
    for v in ("t_star", "u_bulk", "mach_max", "mass", "snapshot_velocity", "snapshot_deformation_rate"):
        assert v in ds
    for v in list(ds.data_vars) + list(ds.coords):
        assert "units" in ds[v].attrs and "long_name" in ds[v].attrs, v
    for a in ("H", "L", "nu", "f0", "spinup_end_t_star", "code_version", "mlups", "wall_time_s"):
        assert a in ds.attrs
    assert ds.attrs["H"] == 24 and ds.attrs["L"] == 48
    assert ds.sizes["time"] == 7 and np.all(np.isfinite(ds.u_bulk)) and ds.u_bulk[-1] > 0
    assert ds.attrs["status"] == "complete"


def test_cli_rejects_bad_case_before_compute(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("phi: 0.5\nagglomerat: doublet\n")
    out = tmp_path / "out.nc"
    r = _cli("run", str(path), "--out", str(out), cwd=tmp_path)
    assert r.returncode == 2
    assert "agglomerat" in r.stderr and "phi" in r.stderr
    assert not out.exists()
