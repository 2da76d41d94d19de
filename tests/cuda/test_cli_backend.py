"""``backend: cuda`` through the CLI on numba's CUDA simulator (this folder's conftest switches it
on for the subprocesses too): the fluid, the immersed boundaries and the body solves on the
device. A tiny coupled case runs and reads back, a run stopped on the CPU resumes on the device
and one stopped on the device resumes on the CPU, all equal to the CPU run to round-off (float64;
the device fluid step differs from the CPU kernel by at most ~1e-16 a step,
tests/cuda/test_device_fluid.py, the device forcing by round-off of its sums' order,
tests/cuda/test_device_ibm.py); two doublets give F_n* equal to 1e-6 (its float32 storage)."""
import numpy as np
import pytest
import xarray as xr

from tests.cuda.cudasim import simulator_or_skip

simulator_or_skip()

#: 4 x 4 x 8 nodes, one sphere of radius 1.2, 6 steps: the simulator runs a thread at a time
TINY = {"agglomerate": "sphere", "phi": 0.05, "a_over_H": 0.3, "resolution": {"a": 1.2, "steps_per_shear_time": 40},
        "ibm": {"calibrated": False, "n_iter": 1}, "initial_flow": "developed", "mach_cap": 0.3,
        "time": {"spinup": 0.05, "stats": 0.1}, "sampling": {"every": 0.05}, "precision": "float64",
        "checkpoint": {"keep": True}}
COMPARED = ("u_bulk", "mach_max", "mass", "agglomerate_position", "agglomerate_velocity",
            "agglomerate_angular_velocity", "sphere_hydrodynamic_force", "sphere_hydrodynamic_torque")


def _close(a, b):
    for v in COMPARED:
        scale = float(np.abs(a[v].values).max()) or 1.0
        np.testing.assert_allclose(b[v].values, a[v].values, rtol=0, atol=1e-12 * scale, err_msg=v)


@pytest.fixture(scope="module")
def cpu_run(tmp_path_factory, cli, write_case):
    d = tmp_path_factory.mktemp("backend")
    path = write_case(d / "tiny.yaml", TINY)
    r = cli("run", path, "--out", d / "cpu.nc", "--threads", "1", cwd=d)
    assert r.returncode == 0, r.stderr
    return d, path


@pytest.fixture(scope="module")
def cuda_run(cpu_run, cli):
    d, path = cpu_run
    r = cli("run", path, "--out", d / "cuda.nc", "--threads", "1", "--backend", "cuda", cwd=d)
    assert r.returncode == 0, r.stderr
    return d, path


def test_a_coupled_case_runs_on_the_device_and_reads_back(cuda_run):
    d, path = cuda_run
    with xr.open_dataset(d / "cpu.nc") as a, xr.open_dataset(d / "cuda.nc") as b:
        assert b.attrs["status"] == "complete" and b.attrs["backend_device"] == "numba CUDA simulator"
        assert b.attrs["case_backend"] == "cuda" and a.attrs["backend_device"] == "cpu"
        assert b.sizes["time"] == a.sizes["time"] == 4
        _close(a, b)


def test_the_output_says_what_ran_where(cuda_run):
    d, _ = cuda_run
    with xr.open_dataset(d / "cuda.nc") as b, xr.open_dataset(d / "cpu.nc") as a:
        for part in ("ran_fluid", "ran_immersed_boundaries", "ran_body_solves"):
            assert b.attrs[part] == "device: numba CUDA simulator" and a.attrs[part] == "host CPU"
        assert b.attrs["ran_contacts_and_time_integration"] == "host CPU"


#: two doublets in 10 x 5 x 5 nodes: their contact forces
DOUBLETS = dict(TINY, agglomerate="doublet", phi=0.11, a_over_H=0.25, time={"spinup": 0.05, "stats": 0.05})


def test_doublets_on_the_device_give_the_cpu_contact_forces(tmp_path, cli, write_case):
    path = write_case(tmp_path / "doublets.yaml", DOUBLETS)
    for backend in ("cpu", "cuda"):
        r = cli("run", path, "--out", tmp_path / f"{backend}.nc", "--threads", "1", "--backend", backend, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    with xr.open_dataset(tmp_path / "cpu.nc") as a, xr.open_dataset(tmp_path / "cuda.nc") as b:
        assert a.sizes["contact"] == 2 and np.abs(a["Fn_star"].values).max() > 1.0
        for v in ("u_bulk", "Fn_star"):
            scale = float(np.abs(a[v].values).max())
            np.testing.assert_allclose(b[v].values, a[v].values, rtol=0, atol=1e-6 * scale, err_msg=v)


def test_a_checkpoint_moves_from_the_cpu_to_the_device_and_back(cpu_run, cli):
    """Two steps on the CPU, two more resumed on the device, the rest resumed on the CPU: the
    uninterrupted CPU run's output to round-off (both moves of a checkpoint in one chain)."""
    d, path = cpu_run
    out = d / "moved.nc"
    for backend, extra in (("cpu", ["--stop-after-steps", "2"]), ("cuda", ["--resume", "--stop-after-steps", "2"]),
                           ("cpu", ["--resume"])):
        r = cli("run", path, "--out", out, "--threads", "1", "--backend", backend, *extra, cwd=d)
        assert r.returncode == 0, r.stderr
        if "--stop-after-steps" in extra:
            assert "interrupted" in r.stdout, r.stdout
        if "--resume" in extra:
            assert "resumed from" in r.stderr, r.stderr
    with xr.open_dataset(d / "cpu.nc") as a, xr.open_dataset(out) as b:
        assert b.attrs["status"] == "complete" and b.attrs["case_backend"] == "cpu"
        _close(a, b)
