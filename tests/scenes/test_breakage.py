"""Agglomerates that break (case key ``bonds``): a free doublet in simple shear breaks in the step
its tensile load first exceeds the strength and not before, and never with a strength above its
peak; every bond option runs through the CLI and reads back; an infinite strength changes no
output; a run with fragments resumes from its checkpoint bitwise.

The shear reference: a touching doublet in creeping simple shear carries
F_n* = 19.2 sin(2 phi) (physics sheet 4c); its peak is held to the a = 3 tolerance of the
resolution study (5.2 %, tests/scenes/test_shear_validation.py)."""
import os
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
import yaml

from solver.run import loop as run_mod
from solver.case import settings as settings_mod
from solver.validation.shear import FN_REF

from tests.scenes.test_shear_validation import TOLERANCE
from tests.test_cli_scenes import run_cli

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: the doublet starts at 80 degrees from the flow in the flow-gradient plane; it turns towards
#: the extensional axis (45 degrees), where its tensile load peaks, after about 1 / gamma
PHI0 = np.radians(80.0)
SPINUP, STATS, T = 0.3, 1.0, 500


def _shear(tmp_path, name, bonds=None):
    spec = {"scene": "couette", "agglomerate": "doublet", "resolution": {"a": 3, "steps_per_shear_time": T},
            "box_over_a": [12, 12, 12], "initial_axis": [float(np.cos(PHI0)), 0.0, float(np.sin(PHI0))],
            "time": {"spinup": SPINUP, "stats": STATS}, "ibm": {"n_iter": 1},
            "sampling": {"every": 0.05, "trace_agglomerates": 1, "trace_every": 1}, "precision": "float64"}
    if bonds is not None:
        spec["bonds"] = bonds
    out = str(tmp_path / f"{name}.nc")
    assert run_mod.CaseRun(settings_mod.from_case(spec), out).run() == "complete"
    with xr.open_dataset(out) as ds:
        return ds.load()


@pytest.fixture(scope="module")
def unbreakable(tmp_path_factory):
    return _shear(tmp_path_factory.mktemp("shear"), "unbreakable")


def _window_trace(ds):
    t = ds.trace_t_star.values
    sel = t > SPINUP + 1e-9
    return t[sel], ds.trace_Fn_star.values[sel, 0].astype(np.float64)


def test_doublet_in_shear_breaks_in_the_step_its_load_crosses_the_strength(unbreakable, tmp_path):
    t, fn = _window_trace(unbreakable)
    peak = fn.max()
    assert abs(peak / FN_REF - 1) < TOLERANCE[3][1]  # the creeping-flow peak, 19.2
    assert 0.3 < t[np.argmax(fn)] < SPINUP + STATS - 0.2  # an interior peak: the load rose and fell
    strength = 0.9 * peak
    k = int(np.flatnonzero(fn > strength)[0])
    ds = _shear(tmp_path, "breaks", {"tensile": float(strength)})
    assert ds.attrs["status"] == "complete"
    assert float(ds.bond_failure_t_star[0]) == pytest.approx(t[k], abs=0.1 / T)
    assert int(ds.bond_failure_mode[0]) == 1  # tensile
    # its load at failure is the unbreakable run's at that step; not before: the runs agree bitwise
    tb, fb = _window_trace(ds)
    assert np.array_equal(fb[:k + 1], fn[:k + 1].astype(np.float32).astype(np.float64))
    assert float(ds.bond_failure_Fn_star[0]) == pytest.approx(fn[k], rel=1e-6)
    assert np.isnan(fb[k + 1:]).all()
    # then two single spheres: fragments at the end, the bond missing, a sphere each as a body
    assert ds.fragment_count.values[-1].tolist() == [2, 0, 0, 0]
    assert ds.body_of_sphere.values[-1].tolist() == [0, 1]
    assert int(ds.bond_intact.values[-1, 0]) == 0 and np.isnan(ds.Fn_star.values[-1, 0])
    # they started at contact (the couette scene has no short-range interactions): no overlap
    assert float(ds.max_overlap_over_a.max()) < 0.01
    x = ds.bond_failure_position.values[0]
    assert np.all(np.isfinite(x))


def test_doublet_in_shear_never_breaks_above_its_peak(unbreakable, tmp_path):
    t, fn = _window_trace(unbreakable)
    ds = _shear(tmp_path, "holds", {"tensile": float(1.01 * fn.max()), "compressive": float(1.01 * np.abs(fn).max())})
    assert np.isnan(ds.bond_failure_t_star.values).all() and ds.bond_intact.values.all()
    _, fb = _window_trace(ds)
    assert np.array_equal(fb, fn.astype(np.float32).astype(np.float64))


CHANNEL = {"a_over_H": 0.2, "resolution": {"a": 3, "steps_per_shear_time": 100}, "initial_flow": "developed",
           "ibm": {"calibrated": False}, "mach_cap": 0.2, "time": {"spinup": 0.1, "stats": 0.3},
           "sampling": {"every": 0.05}, "precision": "float32", "seed": 2, "agglomerate": "quadruplet", "phi": 0.15}
#: strengths low enough that each limit is reached in the tiny channel case (the couple on a
#: doublet: the tetrahedron's bonds carry forces only, Appendix of the seed)
OPTIONS = {"tensile": {"tensile": 0.3}, "compressive": {"compressive": 0.3}, "tangential": {"tangential": 1.0},
           "moment": {"moment": 0.05}}
SHAPE = {"moment": {"agglomerate": "doublet", "phi": 0.1}}


def _cli(tmp_path, name, spec):
    return xr.open_dataset(run_cli(tmp_path, name, spec)).load()


@pytest.mark.parametrize("mode", sorted(OPTIONS))
def test_every_bond_option_through_the_cli(tmp_path, mode):
    ds = _cli(tmp_path, mode, dict(CHANNEL, bonds=OPTIONS[mode], **SHAPE.get(mode, {})))
    assert ds.attrs["status"] == "complete"
    for v in [v for v in ds.data_vars if v.startswith(("bond_", "fragment_", "body_of"))]:
        assert ds[v].attrs.get("units") and ds[v].attrs.get("long_name"), v
    code = ["tensile", "compressive", "tangential", "moment"].index(mode) + 1
    failed = np.isfinite(ds.bond_failure_t_star.values)
    assert failed.any() and set(ds.bond_failure_mode.values[failed].tolist()) == {code}
    assert (ds.bond_failure_mode.values[~failed] == 0).all()
    assert (ds.bond_failure_t_star.values[failed] > 0.1).all()  # bonds hold during the spin-up
    # the last sample: broken bonds carry no F_n*, the intact ones do; every sphere in one body
    last = ds.isel(time=-1)
    intact = last.bond_intact.values.astype(bool)
    assert np.isnan(last.Fn_star.values[~intact]).all() and np.isfinite(last.Fn_star.values[intact]).all()
    sizes = np.arange(1, 5)
    assert int((last.fragment_count.values * sizes).sum()) == ds.sizes["sphere"]
    assert int(last.fragment_count.values.sum()) == np.unique(last.body_of_sphere.values).size
    assert float(ds.contact_residual.max()) < 1e-6  # the split of every bond graph balances
    strength = float(ds.bond_strength.sel(failure_mode=mode))
    load = {"tensile": ds.bond_failure_Fn_star, "compressive": -ds.bond_failure_Fn_star,
            "tangential": ds.bond_failure_Ft_star, "moment": ds.bond_failure_moment_star}[mode]
    assert (load.values[failed] > strength).all()


def test_infinite_strengths_change_no_output(tmp_path):
    a = _cli(tmp_path, "none", CHANNEL)
    b = _cli(tmp_path, "inf", dict(CHANNEL, bonds={"tensile": float("inf"), "moment": float("inf")}))
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        assert np.array_equal(a[v].values, b[v].values) if a[v].dtype.kind in "OSU" else \
            np.array_equal(a[v].values, b[v].values, equal_nan=True), v


def test_a_run_with_fragments_resumes_bitwise(tmp_path, cli):
    """Stopped after the first failures and resumed in a new process (nothing cached from the
    first part: every bond graph's splitter is rebuilt), a run whose bonds go on failing after
    the resume equals the uninterrupted run in every variable, bitwise."""
    spec = dict(CHANNEL, bonds={"tensile": 0.3}, time={"spinup": 0.1, "stats": 0.2})
    (tmp_path / "case.yaml").write_text(yaml.safe_dump(spec))
    r = cli("run", "case.yaml", "--out", "whole.nc", "--threads", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    stop = 11  # the first failures at step 11 (the first of the window), more at step 12
    r = cli("run", "case.yaml", "--out", "part.nc", "--threads", "1", "--stop-after-steps", stop, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    with xr.open_dataset(tmp_path / "part.nc") as ds:
        assert ds.attrs["status"] == "interrupted" and np.isfinite(ds.bond_failure_t_star.values).any()
    r = cli("run", "case.yaml", "--out", "part.nc", "--threads", "1", "--resume", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    with xr.open_dataset(tmp_path / "whole.nc") as a, xr.open_dataset(tmp_path / "part.nc") as b:
        T = a.attrs["steps_per_shear_time"]
        t_fail = a.bond_failure_t_star.values
        assert (t_fail < (stop + 0.5) / T).sum() >= 1 and (t_fail > (stop + 0.5) / T).sum() >= 1  # before and after
        assert set(a.data_vars) == set(b.data_vars)
        for v in a.data_vars:
            same = np.array_equal(a[v].values, b[v].values) if a[v].dtype.kind in "OSU" else \
                np.array_equal(a[v].values, b[v].values, equal_nan=True)
            assert same, v


@pytest.mark.parametrize("bonds,key", [({"tensile": -1.0}, "bonds.tensile"), ({"moment": "strong"}, "bonds.moment"),
                                       ({"compressive": float("nan")}, "bonds.compressive"),
                                       ({"shear": 1.0}, "shear")])
def test_bad_strengths_are_refused_naming_the_key(tmp_path, bonds, key):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(dict(CHANNEL, bonds=bonds)))
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "solver", "run", str(path), "--out", str(tmp_path / "bad.nc")],
                       cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 2 and key in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "bad.nc").exists()


def test_bonds_need_agglomerates_of_two_or_more_spheres():
    with pytest.raises(settings_mod.case_mod.CaseError, match="bonds.tensile"):
        settings_mod.from_case(dict(CHANNEL, agglomerate="sphere", bonds={"tensile": 1.0}))
