"""Every scene and every agglomerate shape a case YAML can reach, run through the CLI on a tiny
case, with its netCDF read back: `python -m solver run CASE.yaml --out OUT.nc`."""
import os
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
import yaml

from solver.validation.analytic import duct_velocity_and_rotation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHANNEL = {"a_over_H": 0.2, "resolution": {"a": 3, "steps_per_shear_time": 100}, "initial_flow": "developed",
           "ibm": {"calibrated": False}, "mach_cap": 0.2,
           "time": {"spinup": 0.1, "stats": 0.15}, "sampling": {"every": 0.05, "snapshots": [0.2]},
           "precision": "float32", "seed": 2}
CASES = {
    "channel_single_phase_symmetric": dict(CHANNEL, agglomerate="none", h_over_H=0.2, contraction="symmetric"),
    "channel_sphere": dict(CHANNEL, agglomerate="sphere", phi=0.05),
    "channel_doublet_ridge": dict(CHANNEL, agglomerate="doublet", phi=0.1, h_over_H=0.2),
    # from the developed flow at rest (an impulsive start; the others start moving with the flow)
    "channel_triplet": dict(CHANNEL, agglomerate="triplet", phi=0.12, initial_agglomerate_motion="rest"),
    "channel_quadruplet_float64": dict(CHANNEL, agglomerate="quadruplet", phi=0.15, precision="float64"),
    # the other switches a case can reach: BGK, peskin4 kernel with one pass, seed prefactor, from rest
    "channel_doublet_options": dict(CHANNEL, agglomerate="doublet", phi=0.1, initial_flow="rest",
                                    collision={"model": "bgk"}, ibm={"calibrated": False, "kernel": "peskin4", "n_iter": 1},
                                    interactions={"prefactor": "seed"},
                                    sampling={"every": 0.05, "trace_agglomerates": 2, "trace_every": 2}),
    # the rigid inner fluid (no inner cells) at the lowest density ratio it allows
    "channel_doublet_rigid_inner": dict(CHANNEL, agglomerate="doublet", phi=0.1, density_ratio=1.2,
                                        ibm={"calibrated": False, "inner": "rigid"}),
    # the calibrated lubrication law (tabulated correction, a = 3)
    "channel_quadruplet_calibrated": dict(CHANNEL, agglomerate="quadruplet", phi=0.15,
                                          interactions={"prefactor": "calibrated"}),
    "couette_doublet": {"scene": "couette", "agglomerate": "doublet", "box_over_a": [4, 4, 4],
                        "resolution": {"a": 3, "steps_per_shear_time": 400}, "time": {"spinup": 0.0, "stats": 0.02},
                        "sampling": {"every": 0.01}, "precision": "float64"},
    "periodic_box_sphere": {"scene": "periodic_box", "agglomerate": "sphere", "box_over_a": 4,
                            "resolution": {"a": 3, "steps_per_shear_time": 660}, "time": {"spinup": 0.0, "stats": 0.02},
                            "sampling": {"every": 0.01}, "precision": "float64"},
    "granular_box": {"scene": "granular_box", "agglomerate": "sphere", "n_agglomerates": 12, "box_over_a": [8, 8, 8],
                     "resolution": {"a": 3, "steps_per_shear_time": 660}, "time": {"spinup": 0.0, "stats": 0.5},
                     "sampling": {"every": 0.1}},
}


def run_cli(tmp_path, name, spec):
    """``python -m solver run`` on the case ``spec`` written to ``<name>.yaml``; returns the output path."""
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec))
    out = tmp_path / f"{name}.nc"
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "solver", "run", str(path), "--out", str(out), "--threads", "1"],
                       cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return out


@pytest.mark.parametrize("name", sorted(CASES))
def test_scene_through_the_cli(name, tmp_path):
    spec = CASES[name]
    out = run_cli(tmp_path, name, spec)
    assert not os.path.exists(f"{out}.ckpt.npz")
    ds = xr.open_dataset(out)
    assert ds.attrs["status"] == "complete" and ds.attrs["Conventions"] == "CF-1.8"
    assert yaml.safe_load(ds.attrs["case_yaml"])["scene"] == spec.get("scene", "channel")
    assert not any("." in k for k in ds.attrs)
    for v in list(ds.data_vars) + list(ds.coords):
        assert "units" in ds[v].attrs and ds[v].attrs.get("long_name"), v
    scene = spec.get("scene", "channel")
    if scene == "granular_box":
        assert ds.attrs["n_spheres"] == 12 and ds.sizes["time"] >= 2
        assert np.isfinite(ds.kinetic_energy_solids).all() and float(ds.kinetic_energy_solids[0]) > 0
        return
    assert np.isfinite(ds.u_bulk).all() and np.isfinite(ds.mass).all()
    if scene == "channel" and spec["agglomerate"] == "none":
        assert "Fn_star" not in ds and float(ds.u_bulk[-1]) > 0 and ds.sizes["snapshot"] == 1
        return
    kind = spec["agglomerate"]
    assert set(ds.agglomerate_kind.values) == {kind}
    contacts = {"sphere": 0, "doublet": 1, "triplet": 3, "quadruplet": 6}[kind]
    assert ds.sizes["contact"] == contacts * ds.sizes["agglomerate"]
    if scene == "periodic_box":
        # a fixed sphere in a uniform flow: drag along +x, K of order one (tests/ibm checks its value)
        assert float(ds.drag_force[-1]) > 0 and 0.5 < float(ds.K[-1]) < 3.0
    if scene == "channel":
        # the start: with the developed flow's velocity and rotation at each centre, or at rest
        case = yaml.safe_load(ds.attrs["case_yaml"])
        v0, w0 = ds.agglomerate_velocity.values[0], ds.agglomerate_angular_velocity.values[0]
        if case["initial_flow"] == "developed" and case["initial_agglomerate_motion"] == "flow":
            v, w = duct_velocity_and_rotation(ds.agglomerate_position.values[0], ds.attrs["H"], ds.attrs["f0"],
                                              ds.attrs["mu"])
            np.testing.assert_allclose(v0, v, rtol=1e-12)
            np.testing.assert_allclose(w0, w, rtol=1e-9, atol=1e-15)
            assert np.all(v0[:, 0] > 0)
        else:
            assert not np.any(v0) and not np.any(w0)
    if contacts and scene == "channel":
        steps = ds.attrs["stats_steps"]
        assert steps > 0 and int(ds.Fn_star_pooled_count) == steps * ds.sizes["contact"]
        sampling = yaml.safe_load(ds.attrs["case_yaml"])["sampling"]
        n_traced = min(sampling["trace_agglomerates"], ds.sizes["agglomerate"])
        assert np.isfinite(ds.trace_Fn_star).all() and ds.sizes["trace_contact"] == contacts * n_traced
        assert ds.sizes["trace_time"] == int(ds.step[-1]) // sampling["trace_every"]
        assert float(ds.max_overlap_over_a.max()) < 0.05
