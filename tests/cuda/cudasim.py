"""Helpers of the CUDA tests (on numba's CUDA simulator, switched on by this folder's conftest)."""
import numpy as np
import pytest


def simulator_or_skip():
    """Skip the calling test module unless ``numba.cuda`` is numba's CUDA simulator."""
    from solver import cuda as backend
    try:
        sim = backend.simulated()
    except backend.BackendError as err:
        pytest.skip(f"numba's CUDA simulator cannot load: {err}", allow_module_level=True)
    if not sim:
        pytest.skip("numba.cuda was imported for a real device before the simulator could be switched on",
                    allow_module_level=True)


def pair(geo, nu=0.3, force=(1e-4, 2e-5, -1e-5), dtype=np.float64, seed=1):
    """A CPU ``Fluid`` and a ``DeviceFluid`` on ``geo`` in the same random pre-collision state
    (populations 5 % off their weights at every fluid node)."""
    from solver.cuda.fluid import DeviceFluid
    from solver.lbm import collision, fluid, lattice
    r = collision.rates(nu)
    cpu = fluid.Fluid(geo, r, force, dtype)
    dev = DeviceFluid(geo, r, force, dtype)
    nodes = cpu.fluid_nodes
    f0 = lattice.w[:, None] * (1 + 0.05 * np.random.default_rng(seed).standard_normal((19, nodes.size)))
    cpu.set_populations(nodes, f0)
    dev.set_populations(nodes, f0)
    return cpu, dev


def live(fl):
    """Mask of the population slots a later step can read: all but the ghost x columns of a
    periodic x axis (the CPU kernel also writes its unfolded values there, the device kernel
    only the folded ones; neither reads them)."""
    NZ, NY, NX = fl.shape
    m = np.ones((NZ, NY, 19, NX), dtype=bool)
    if fl.geometry.periodic[0]:
        m[..., 0] = m[..., NX - 1] = False
    return m.ravel()
