"""The device fluid (``solver.cuda.fluid.DeviceFluid``) on numba's CUDA simulator against the CPU
fluid (``solver.lbm.fluid.Fluid``), float64 on tiny grids: the step on a duct, the ridge channel,
a ridge across x = 0, periodic y and z, moving walls and a forced step; the observables the time
loop and the immersed boundaries read; checkpoints across the backends; float32; the backend
choice.

Tolerances (float64): the device step does the CPU kernel's operations in the same order, so the
two differ only where the CPU kernel contracts a*b + c into fused multiply-adds (its
``fastmath={"contract"}``; the simulator rounds every operation): a few roundings of O(1) terms
(rho ~ 1, ulp 2.2e-16) per population and step, on deviations of ~1e-2. ``STEP_ATOL`` = 1e-15
per step bounds that with a margin (measured: at most 7e-17 in four steps). Moments and the
diagnostics are sums in float64 in another order than the CPU's where noted: relative 1e-13.
"""
import os
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

import cudasim

cudasim.simulator_or_skip()

from solver import cuda as backend  # noqa: E402
from solver.cuda.fluid import DeviceFluid  # noqa: E402
from solver.lbm import diagnostics, geometry  # noqa: E402
from solver.lbm.fluid import Fluid  # noqa: E402

STEP_ATOL = 1e-15
SUM_RTOL = 1e-13

#: (periodic, ridge, wall velocity) of the step comparisons, on 6 x 6 x 8 nodes
CASES = {
    "duct": ((True, False, False), None, None),
    "ridge": ((True, False, False), geometry.Ridge(3, 2, 4), None),
    "symmetric ridge across x = 0": ((True, False, False), geometry.Ridge(2, 0, 2, symmetric=True), None),
    "periodic y and z": ((True, True, True), None, None),
    "moving walls": ((True, True, False), None, {"z-": (-0.01, 0.0, 0.0), "z+": (0.01, 0.005, 0.0)}),
}


def _geo(name, n=(6, 6, 8)):
    periodic, ridge, walls = CASES[name]
    return geometry.Geometry(*n, periodic, ridge, walls or {})


def _assert_same(cpu, dev, steps):
    live = cudasim.live(cpu)
    assert_allclose(dev.host_populations()[live], cpu.f[live], rtol=0, atol=STEP_ATOL * steps)
    assert (dev.parity, dev.time) == (cpu.parity, cpu.time)


@pytest.mark.parametrize("name", list(CASES))
def test_step_matches_the_cpu_kernel(name):
    """Three steps (even, odd with its periodic fold, even): every population slot a later step
    reads, after each."""
    cpu, dev = cudasim.pair(_geo(name))
    for n in range(1, 4):
        cpu.step()
        dev.step()
        _assert_same(cpu, dev, n)
    assert np.abs(cpu.f).max() > 1e-3  # a live state, not zeros


def _runs_and_field(fl, rng):
    """A force field on a few x-runs (one wraps past x = nx at a periodic x) and the runs in the
    ``Fluid.step`` form (row_first, x0, length); zero off the runs and at solid nodes."""
    NZ, NY, NX = fl.shape
    nx = fl.geometry.nx
    runs = {(2 * NY + 3): [(5, 3)], (4 * NY + 2): [(1, 2), (4, 2)], (6 * NY + 5): [(2, 4)]}  # row: [(x0, len)]
    F = np.zeros((3, fl.N))
    row_first, x0, length = [0], [], []
    for row in range(NZ * NY):
        for a, m in runs.get(row, []):
            x = (np.arange(a, a + m) - 1) % nx + 1
            n = row * NX + x
            F[:, n] = 1e-3 * rng.standard_normal((3, m)) * ~fl.geometry.solid.ravel()[n]
            x0.append(a)
            length.append(m)
        row_first.append(len(x0))
    return F, tuple(np.array(v, dtype=np.int64) for v in (row_first, x0, length))


@pytest.mark.parametrize("on_runs", [True, False], ids=["on runs", "dense field"])
def test_forced_step_matches_the_cpu_kernel(on_runs):
    """A node force field, read on its x-runs (a run across the periodic x boundary) or at every
    node, on both parities; an unforced step after each (the device clears the force)."""
    cpu, dev = cudasim.pair(_geo("ridge"))
    rng = np.random.default_rng(7)
    for n in range(1, 5):
        F, runs = _runs_and_field(cpu, rng)
        if n % 2:
            cpu.step(F, runs if on_runs else None)
            dev.step(F, runs if on_runs else None)
        else:
            cpu.step()
            dev.step()
        _assert_same(cpu, dev, n)
    # the force made a difference: the same steps without it end elsewhere
    free, _ = cudasim.pair(_geo("ridge"))
    free.run(4)
    assert np.abs(free.f - cpu.f)[cudasim.live(cpu)].max() > 1e-6


@pytest.mark.parametrize("steps", [2, 3], ids=["even parity", "odd parity"])
def test_observables_match_the_cpu(steps):
    """What the time loop and the immersed boundaries read: moments at nodes and on x-runs,
    populations, second moments and the deformation rate, the summary, the wall force."""
    cpu, dev = cudasim.pair(_geo("ridge"))
    cpu.run(steps)
    dev.run(steps)
    nodes = cpu.fluid_nodes[::3]
    for a, b in zip(dev.moments_at(nodes), cpu.moments_at(nodes)):
        assert_allclose(a, b, rtol=SUM_RTOL, atol=1e-16)
    assert_allclose(dev.populations_at(nodes), cpu.populations_at(nodes), rtol=0, atol=1e-15)
    assert_allclose(dev.second_moments_at(nodes), cpu.second_moments_at(nodes), rtol=0, atol=1e-16)
    assert_allclose(diagnostics.deformation_rate(dev, nodes), diagnostics.deformation_rate(cpu, nodes),
                    rtol=1e-10, atol=1e-15)
    NZ, NY, NX = cpu.shape
    row = np.array([2 * NY + 3, 4 * NY + 2, 5 * NY + 1], dtype=np.int64)
    x0 = np.array([5, 1, 3], dtype=np.int64)
    ln = np.array([3, 6, 2], dtype=np.int64)  # the first run wraps past x = nx
    base = np.array([0, 3, 9], dtype=np.int64)
    got, ref = np.full((12, 4), -1.0), np.full((12, 4), -1.0)
    dev.moments_on_runs(row, x0, ln, base, got)
    cpu.moments_on_runs(row, x0, ln, base, ref)
    assert_allclose(got, ref, rtol=SUM_RTOL, atol=1e-16)
    s, t = diagnostics.summary(dev), diagnostics.summary(cpu)
    for k in ("mass", "u_bulk", "u_max", "mach_max"):
        assert getattr(s, k) == pytest.approx(getattr(t, k), rel=SUM_RTOL), k
    assert s.where_max == t.where_max
    # ~500 link terms 2 (f + w) ~ 0.1 summed in another order: n eps |term| ~ 1e-14
    assert_allclose(dev.wall_momentum(), cpu.wall_momentum(), rtol=0, atol=1e-13)
    R, U = dev.fields()
    Rc, Uc = cpu.fields()
    assert_allclose(R, Rc, rtol=SUM_RTOL)
    assert_allclose(U, Uc, rtol=1e-10, atol=1e-16)


def test_a_thread_per_item_as_on_a_device(monkeypatch):
    """The launches a device gets (a thread per node, link, copied value and row; the simulator
    runs one thread per launch and lets the kernels' grid-stride loops cover the items): a forced
    and an unforced step, the moments, the summary and the wall force equal the CPU's."""
    from solver.cuda import fluid as device_fluid
    monkeypatch.setattr(device_fluid, "SIMULATED", False)
    cpu, dev = cudasim.pair(_geo("moving walls"))
    F, runs = _runs_and_field(cpu, np.random.default_rng(3))
    cpu.step(F, runs)
    dev.step(F, runs)
    cpu.step()
    dev.step()
    _assert_same(cpu, dev, 2)
    nodes = cpu.fluid_nodes[::5]
    for a, b in zip(dev.moments_at(nodes), cpu.moments_at(nodes)):
        assert_allclose(a, b, rtol=SUM_RTOL, atol=1e-16)
    s, t = diagnostics.summary(dev), diagnostics.summary(cpu)
    assert s.mass == pytest.approx(t.mass, rel=SUM_RTOL) and s.where_max == t.where_max
    assert_allclose(dev.wall_momentum(), cpu.wall_momentum(), rtol=0, atol=1e-13)
    assert np.abs(dev.wall_momentum()).max() > 1e-6  # the walls move: links were summed


def test_summary_reports_the_first_non_finite_node():
    """A NaN population: the summary is NaN and names the node, as on the CPU."""
    cpu, dev = cudasim.pair(_geo("duct"))
    cpu.run(2)
    dev.run(2)
    NZ, NY, NX = cpu.shape
    bad = (4 * NY + 3) * NX + 2
    for fl in (cpu, dev):
        f = fl.host_populations().copy()
        f[fl.pop_index(bad) + 5 * NX] = np.nan  # direction 5 is read from the node's own slot at parity 0
        fl.load_populations(f, fl.parity, fl.time)
    s, t = diagnostics.summary(dev), diagnostics.summary(cpu)
    assert np.isnan(s.u_max) and np.isnan(t.u_max)
    assert s.where_max == t.where_max == (1, 2, 3)


@pytest.mark.parametrize("first", ["cpu", "cuda"])
def test_checkpoints_are_read_by_the_other_backend(first):
    """Three steps on one backend, its population array, parity and time loaded into the other,
    two more steps there: the state of five steps on the CPU."""
    cpu, dev = cudasim.pair(_geo("ridge"))
    a, b = (cpu, dev) if first == "cpu" else (dev, cpu)
    a.run(3)
    b.load_populations(a.host_populations().copy(), a.parity, a.time)
    b.run(2)
    ref, _ = cudasim.pair(_geo("ridge"))
    ref.run(5)
    live = cudasim.live(ref)
    assert_allclose(b.host_populations()[live], ref.f[live], rtol=0, atol=5 * STEP_ATOL)
    assert (b.parity, b.time) == (1, 5)


def test_initialise_gives_the_cpu_equilibrium():
    cpu, dev = cudasim.pair(_geo("moving walls"))
    nodes = cpu.fluid_nodes
    rng = np.random.default_rng(2)
    rho, u = 1 + 0.01 * rng.standard_normal(nodes.size), 0.01 * rng.standard_normal((3, nodes.size))
    cpu.initialise(rho, u)
    dev.initialise(rho, u)
    assert np.array_equal(dev.host_populations(), cpu.f)
    cpu.step()
    dev.step()
    _assert_same(cpu, dev, 1)


def test_float32_step_stays_float32_and_matches():
    """float32 populations: the device computes in float32 (constants in the dtype) and agrees
    with the CPU's float32 kernel to float32 round-off (eps 1.2e-7 of O(1) terms per step)."""
    cpu, dev = cudasim.pair(_geo("ridge"), dtype=np.float32)
    assert dev.host_populations().dtype == np.float32
    for n in range(1, 4):
        cpu.step()
        dev.step()
        live = cudasim.live(cpu)
        assert_allclose(dev.host_populations()[live], cpu.f[live], rtol=0, atol=4e-7 * n)


def test_backend_choice():
    assert backend.check_backend("cpu") == "cpu"
    assert backend.available() == "numba CUDA simulator"
    geo = _geo("duct")
    from solver.lbm import collision
    assert type(backend.make_fluid("cpu", geo, collision.rates(0.3))) is Fluid
    assert type(backend.make_fluid("cuda", geo, collision.rates(0.3))) is DeviceFluid
    with pytest.raises(backend.BackendError, match="allowed set: cpu | cuda"):
        backend.check_backend("gpu")


def test_without_simulator_the_error_names_what_is_missing():
    """Without the simulator, on a machine without numba-cuda or a GPU, ``available`` raises a
    BackendError that says what to install or that no GPU is usable (on a GPU machine with
    numba-cuda it names the device)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}
    code = ("from solver import cuda\n"
            "try:\n    print('OK', cuda.available())\n"
            "except cuda.BackendError as e:\n    print('ERR', e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120).stdout
    assert out.startswith("OK") and "simulator" not in out or (
        out.startswith("ERR") and ("pip install -e \".[cuda]\"" in out or "no usable NVIDIA GPU" in out)), out
