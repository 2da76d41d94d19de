"""Units, case defaults and the command line (single-phase channel); the one set of bad case
files, each refused through the CLI before any output is written."""
import numpy as np
import pytest
import xarray as xr
import yaml

from solver.case import schema as case
from solver.case import settings
from solver.case import units


def test_paper_setting():
    u = units.channel_units(channel=units.Channel(Re_w=2.6), resolution=units.Resolution(a=6, steps_per_shear_time=1320))
    assert (u.H, u.L) == (120, 240)
    assert abs(u.nu - 1.614) < 1e-3
    assert abs(u.f0 - 4.08e-5) < 0.01e-5
    assert abs(0.5 * u.H ** 1.5 * u.f0 ** 0.5 / u.nu - 2.6) < 1e-9  # eq. 1
    assert abs(4 * u.H * u.tau_w - u.H ** 2 * u.f0) < 1e-15  # force balance
    assert u.mach_expected < 0.05  # the seed's "never above 0.05"
    assert u.steps_per_shear_time == 1320


def test_mach_target_sets_time_step():
    u = units.channel_units(resolution=units.Resolution(a=6, mach=0.05))
    assert abs(u.mach_expected - 0.05) < 1e-12


def test_defaults_are_the_seed_values():
    c = case.validate({})
    assert c["Re_w"] == 2.6 and c["a_over_H"] == 0.05 and c["density_ratio"] == 2.5
    assert c["resolution"] == {"a": 6, "steps_per_shear_time": 1320, "mach": None}
    assert c["time"] == {"spinup": 50, "stats": 150} and c["w_over_L"] == 0.1 and c["L_over_H"] == 2.0


#: a valid single-phase channel case that runs in seconds; every bad case changes it
SMALL = {"agglomerate": "none", "h_over_H": 0.2, "resolution": {"a": 1.2, "steps_per_shear_time": 400},
         "time": {"spinup": 0.5, "stats": 1.0}, "sampling": {"every": 0.25, "snapshots": [1.0]},
         "precision": "float64"}


@pytest.fixture(scope="module")
def tiny_case(tmp_path_factory, write_case):
    d = tmp_path_factory.mktemp("cli")
    return d, write_case(d / "case.yaml", SMALL)


def test_cli_units(tiny_case, cli):
    d, path = tiny_case
    r = cli("units", path, cwd=d)
    assert r.returncode == 0, r.stderr
    assert "nu = mu" in r.stdout and "f0" in r.stdout and "run length" in r.stdout


def test_cli_run_writes_self_describing_netcdf(tiny_case, cli):
    d, path = tiny_case
    out = d / "out.nc"
    r = cli("run", path, "--out", out, "--threads", "1", cwd=d)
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


#: bad case files: (change to SMALL, words the error must hold: the key and what is allowed)
BAD_CASES = {
    # misspelt keys, at the top and nested: the allowed keys are listed
    "misspelt-key": ({"agglomerat": "doublet"}, ["unknown key 'agglomerat'", "allowed keys here:", " agglomerate,"]),
    "misspelt-nested-key": ({"resolution": {"a": 1.2, "stpes": 1}},
                            ["unknown key 'resolution.stpes'", "allowed keys here: a, mach, steps_per_shear_time"]),
    # out of range: the range is named
    "below-minimum": ({"phi": -0.1}, ["phi = -0.1", "allowed: >= 0, <= 0.3"]),
    "above-maximum": ({"phi": 0.5}, ["phi = 0.5", "allowed: >= 0, <= 0.3"]),
    "nested-below-minimum": ({"time": {"spinup": -1, "stats": 1.0}}, ["time.spinup = -1", "allowed: >= 0"]),
    "exclusive-minimum": ({"sampling": {"every": 0}}, ["sampling.every = 0", "allowed: > 0"]),
    "radius-zero": ({"resolution": {"a": 0, "steps_per_shear_time": 400}}, ["resolution.a = 0", "allowed: > 0"]),
    "length-zero": ({"L_over_H": 0}, ["L_over_H = 0", "allowed: > 0"]),
    "reynolds-zero": ({"Re_w": 0}, ["Re_w = 0", "allowed: > 0"]),
    "ridge-too-high": ({"h_over_H": 0.5}, ["h_over_H = 0.5", "allowed: >= 0, < 0.5"]),
    "not-in-set": ({"precision": "float16"}, ["precision = 'float16'", "allowed: one of float32 | float64"]),
    "unknown-agglomerate": ({"agglomerate": "pentuplet"},
                            ["agglomerate = 'pentuplet'", "one of none | sphere | doublet | triplet | quadruplet"]),
    # wrong types
    "string-for-number": ({"phi": "abc"}, ["phi = 'abc'", "not of type 'number'", "allowed: >= 0, <= 0.3"]),
    "list-for-number": ({"phi": [0.1]}, ["phi = [0.1]", "not of type 'number'"]),
    "nested-string-for-number": ({"resolution": {"a": "six", "steps_per_shear_time": 400}},
                                 ["resolution.a = 'six'", "not of type 'number'", "allowed: > 0"]),
    # ranges that depend on other keys (lattice units, scene)
    "ridge-below-one-node": ({"h_over_H": 0.1, "resolution": {"a": 0.2, "steps_per_shear_time": 400}},
                             ["h_over_H = 0.1", "allowed range", "raise resolution.a"]),
    "mach-over-cap": ({"resolution": {"a": 1.2, "steps_per_shear_time": 40}},
                      ["resolution.steps_per_shear_time = 40", "allowed range: steps_per_shear_time >= 122"]),
    "viscosity-too-small": ({"resolution": {"a": 6, "steps_per_shear_time": 1e7}},
                            ["resolution.steps_per_shear_time = 1e+07", "allowed range [0.001, 5.0]"]),
    "no-solids-with-agglomerates": ({"agglomerate": "doublet", "phi": 0}, ["phi = 0", "allowed range (0, 0.3]"]),
    "rigid-inner-fluid-too-light": ({"ibm": {"inner": "rigid"}, "density_ratio": 1.1},
                                    ["ibm.inner = 'rigid'", "density_ratio = 1.1", "allowed range [1.2, inf)"]),
    "viscosity-outside-calibration": ({"agglomerate": "doublet", "resolution": {"a": 3, "steps_per_shear_time": 1500}},
                                      ["nu = 0.35503", "outside the calibrated range [0.806885, 3.22754] at a = 3"]),
    "too-dense-to-place": ({"agglomerate": "quadruplet", "phi": 0.29, "ibm": {"calibrated": False},
                            "resolution": {"a": 2, "steps_per_shear_time": 300}}, ["phi = 0.29", "lower phi"]),
    # several errors at once: all named
    "two-errors": ({"phi": 0.5, "agglomerat": "doublet"}, ["unknown key 'agglomerat'", "phi = 0.5", "<= 0.3"]),
}


@pytest.mark.parametrize("change,words", list(BAD_CASES.values()), ids=list(BAD_CASES))
def test_bad_case_is_refused_before_any_output(tmp_path, cli, write_case, change, words):
    """``run`` exits with status 2 and one error line that names the key and the allowed values,
    without a traceback and without writing any file next to the case."""
    path = write_case(tmp_path / "bad.yaml", {**SMALL, **change})
    out = tmp_path / "out.nc"
    r = cli("run", path, "--out", out, "--threads", "1", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(f"error: {path}: ") and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in r.stderr, (w, r.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]  # no out.nc, checkpoint or temporary


def test_case_file_must_be_a_mapping(tmp_path, cli):
    path = tmp_path / "bad.yaml"
    path.write_text("- 1\n- 2\n")
    r = cli("units", path, cwd=tmp_path)
    assert r.returncode == 2 and "must hold a mapping of keys to values, not list" in r.stderr


def test_calibration_accepts_the_paper_mach_at_a3():
    """a = 3 at the paper's Mach number gives nu = 0.806873, a round-off below the table's lowest
    0.806885: accepted (and interpolated at the end), while a clearly smaller nu is refused."""
    s = settings.from_case({"agglomerate": "doublet", "resolution": {"a": 3, "mach": 0.0464}})
    assert abs(s.units.nu - 0.806873) < 1e-6
    with pytest.raises(case.CaseError, match="outside the calibrated range"):
        settings.from_case({"agglomerate": "doublet", "resolution": {"a": 3, "steps_per_shear_time": 700}})


def test_backend_cuda_without_a_gpu_is_refused_before_any_compute(tmp_path):
    """On a machine without numba-cuda and a GPU (this one, CI) ``--backend cuda`` stops with one
    error line naming the backend and what is missing, and writes nothing."""
    import os
    import subprocess
    import sys

    path = tmp_path / "case.yaml"
    path.write_text(yaml.safe_dump(SMALL))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
    r = subprocess.run([sys.executable, "-m", "solver", "run", str(path), "--out", str(tmp_path / "o.nc"),
                        "--backend", "cuda"], cwd=tmp_path, capture_output=True, text=True, env=env)
    if r.returncode == 0:
        pytest.skip("a usable GPU is present")
    assert r.returncode == 2 and "backend cuda" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "o.nc").exists()
