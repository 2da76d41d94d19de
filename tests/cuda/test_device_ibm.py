"""The immersed boundaries on the device (``solver.cuda.coupling.DeviceIBM`` with a ``DeviceFluid``)
against the CPU path (``solver.ibm.ibm.IBM`` with a ``Fluid``), on numba's CUDA simulator, float64.

Fast: four small scenes that between them reach every branch of the device step (a doublet across
x = 0 near a wall touching a triplet, so that stencils wrap, meet walls, share nodes and reach the
neighbour's inner cells; both kernels; implicit and prescribed motion; with and without warm
start; the lattice, the rigid and no inner fluid; the final slip; a ridge; every axis periodic),
two coupled steps each, and one with the per-sphere sums split over 4 threads of a block. Slow
(``pytest -m slow``, ~6.5 min on the simulator): every golden configuration of
tests/ibm/test_ibm.py, its three steps.

Tolerance: 1e-10 of each output's largest value, the one the IBM's golden tests ask of a rewrite.
The device adds the spread forces into the nodes with atomics and sums per sphere in a tree, so
sums run in another order than on the CPU (round-off 1e-16 relative per operation); a few passes
and steps amplify that by the forcing's gain of order one (measured: at most 6.9e-15).
"""
import numpy as np
import pytest
from numpy.testing import assert_allclose

import cudasim

cudasim.simulator_or_skip()

from solver import cuda as backend  # noqa: E402
from solver.cuda.coupling import DeviceIBM  # noqa: E402
from solver.cuda.fluid import RESIDENT, DeviceFluid  # noqa: E402
from solver.ibm.ibm import IBM  # noqa: E402
from solver.ibm.settings import ForcingSettings  # noqa: E402
from solver.lbm import collision, geometry  # noqa: E402
from solver.lbm.fluid import Fluid  # noqa: E402
from solver.particles import rigid  # noqa: E402

RTOL_MAX = 1e-10

#: the small scenes: (settings of the IBM, implicit coupling, geometry, steps)
SCENES = {
    "implicit-lattice-warm": (dict(), True, dict(periodic=(True, False, False)), 2),
    "prescribed-peskin-cold-ridge-slip": (dict(kernel="peskin4", warm_start=False, n_iter=2, measure_slip=True),
                                          False, dict(periodic=(True, False, False), ridge=geometry.Ridge(3, 4, 6)),
                                          2),
    "implicit-no-inner-periodic": (dict(inner="none", n_iter=2), True, dict(periodic=(True, True, True)), 2),
    "implicit-rigid-inner": (dict(inner="rigid", n_iter=1), True, dict(periodic=(True, False, False)), 2),
}


def _fluid(cls, geo):
    fl = cls(geo, collision.rates(0.4), (1e-5, 2e-6, -1e-6))
    nodes = fl.fluid_nodes
    rng = np.random.default_rng(5)
    fl.initialise(1.0 + 0.01 * rng.normal(size=nodes.size), 0.01 * rng.normal(size=(3, nodes.size)))
    return fl


def _bodies(a):
    """A doublet across x = 0 next to the z = 0 wall, touching a triplet."""
    x = np.array([[0.6, 4.4, 2.3], [4.6, 4.9, 4.4]])
    q = rigid.random_orientation(np.random.default_rng(3), 2)
    rng = np.random.default_rng(4)
    return rigid.Agglomerates.create(["doublet", "triplet"], x, q, a, 1.5, Lx=14.0,
                                     v=rng.normal(size=(2, 3)) * 1e-3, omega=rng.normal(size=(2, 3)) * 1e-4)


def _run(fluid_cls, ibm_cls, settings, implicit, geo_kw, steps, a=1.6):
    kw = dict(settings)
    inner = kw.pop("inner", "lattice")
    slip = kw.pop("measure_slip", False)
    fl = _fluid(fluid_cls, geometry.Geometry(14, 9, 10, **geo_kw))
    agg = _bodies(a)
    ib = ibm_cls(fl, a, ForcingSettings(**kw), inner=inner, measure_slip=slip)
    F_o = np.full((2, 3), 1e-4)
    out = []
    for _ in range(steps):
        fl.prepare()
        if implicit:
            F, T = ib.forces_for(agg, F_o, None)
        else:
            F, T = ib.forces(agg.r, agg.vs, agg.omega[agg.agg])
        rec = dict(F=F, T=T, force=ib.force, Fm=ib.Fm, slip=ib.slip, F_ibm=ib.F_ibm, T_ibm=ib.T_ibm,
                   total=ib.total_force, cells=np.array([ib.n_inner_cells], dtype=float))
        if inner == "lattice":
            rec.update(vol=ib.inner_volume)
        if inner != "none":
            rec.update(P=ib.P_inner, L=ib.L_inner, F_inner=ib.F_inner, T_inner=ib.T_inner)
        if implicit:
            rec.update(v_end=ib.v_end, omega_end=ib.omega_end, L_end=ib.L_end)
            F, T = agg.loads(F, T)
            agg.advance(F + F_o, T, 1.0)
        out.append({k: np.array(v, dtype=np.float64) for k, v in rec.items()})
        fl.step(ib.node_force, ib.slot_runs)
        ib.clear()
    out.append(dict(f=np.array(fl.host_populations(), dtype=np.float64)[cudasim.live(fl)],
                    state=np.concatenate([np.ravel(v) for v in ib.get_state().values() if v is not None])))
    return out


def _same(ref, got):
    for s, (r, g) in enumerate(zip(ref, got)):
        assert r.keys() == g.keys()
        for k in r:
            scale = np.abs(r[k]).max(initial=0.0)
            assert_allclose(g[k], r[k], rtol=0, atol=RTOL_MAX * scale + 1e-300, err_msg=f"step {s}: {k}")


@pytest.mark.parametrize("name", SCENES)
def test_the_device_step_equals_the_cpu_step(name):
    settings, implicit, geo_kw, steps = SCENES[name]
    ref = _run(Fluid, IBM, settings, implicit, geo_kw, steps)
    got = _run(DeviceFluid, DeviceIBM, settings, implicit, geo_kw, steps)
    _same(ref, got)
    assert np.abs(ref[0]["F"]).max() > 1e-4 and np.abs(ref[0]["force"]).max() > 1e-5  # the spheres were forced
    if settings.get("inner", "lattice") == "lattice":
        assert ref[0]["cells"][0] > 0
    else:
        assert ref[0]["cells"][0] == 0


def test_the_per_sphere_sums_with_several_threads_per_block(monkeypatch):
    """The sums over a sphere's markers and box rows split over 4 threads of its block and
    reduced in shared memory (as on a device, where a block has ``coupling.RT`` threads): the
    CPU's results to round-off."""
    from solver.cuda import coupling
    monkeypatch.setattr(coupling, "REDUCE_THREADS", 4)
    settings, implicit, geo_kw, _ = SCENES["implicit-lattice-warm"]
    _same(_run(Fluid, IBM, settings, implicit, geo_kw, 1), _run(DeviceFluid, DeviceIBM, settings, implicit, geo_kw, 1))


def test_the_node_force_stays_on_the_device_and_is_cleared():
    """``node_force`` is the resident field's marker (no host array, no runs), the fluid step
    reads it there, and ``clear`` leaves the field zero for the next step."""
    fl = _fluid(DeviceFluid, geometry.Geometry(14, 9, 10, periodic=(True, False, False)))
    agg = _bodies(1.6)
    ib = backend.make_ibm("cuda", fl, 1.6, ForcingSettings(n_iter=1))
    assert isinstance(ib, DeviceIBM) and isinstance(backend.make_ibm("cpu", _fluid(Fluid, fl.geometry), 1.6), IBM)
    fl.prepare()
    ib.forces_for(agg)
    assert ib.node_force is RESIDENT and ib.slot_runs is None
    assert np.abs(fl._force.copy_to_host()).max() > 1e-6 and fl._rows.copy_to_host().any()
    fl.step(ib.node_force, ib.slot_runs)
    ib.clear()
    assert ib.node_force is None
    assert not np.any(fl._force.copy_to_host()) and not fl._rows.copy_to_host().any()


def test_the_device_ibm_needs_the_device_fluid():
    fl = _fluid(Fluid, geometry.Geometry(14, 9, 10, periodic=(True, False, False)))
    with pytest.raises(backend.BackendError, match="DeviceFluid"):
        DeviceIBM(fl, 1.6)


@pytest.mark.slow
@pytest.mark.parametrize("case", range(7))
def test_every_golden_configuration_on_the_device(case):
    """The golden configurations of the IBM's regression tests (their scene, ten spheres at
    a = 2.5, three steps), device against CPU."""
    from tests.ibm import test_ibm as golden

    kw = golden.GOLDEN_CASES[case]
    ref = golden.golden_run(kw)
    got = golden.golden_run(kw, ibm_cls=DeviceIBM, fluid_cls=DeviceFluid)
    fl = DeviceFluid(geometry.Geometry(26, 15, 16, periodic=kw.get("periodic", (True, False, False))),
                     collision.rates(0.4))
    live = cudasim.live(fl)
    for k in ref:
        r, g = (ref[k][live], got[k][live]) if k == "f" else (ref[k], got[k])
        assert_allclose(g, r, rtol=0, atol=RTOL_MAX * np.abs(r).max(initial=0.0) + 1e-300, err_msg=k)
