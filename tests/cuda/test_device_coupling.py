"""The coupled step with the fluid on the device (numba's CUDA simulator) and the immersed
boundaries on the host (``solver.ibm.ibm.IBM`` reads the moments on its x-runs from the device and
sends its node force on them): against the same steps with the CPU fluid, on a tiny golden
configuration (a doublet across the periodic x boundary near a wall, implicit coupling, two
steps).

Tolerance: the device moments are summed in another order than the CPU's run moments (round-off
1e-16 of rho ~ 1), and the forcing passes are linear in them: loads, node forces and populations
agree to 1e-10 of their largest value, as the IBM golden tests ask of a rewrite.
"""
import numpy as np
from numpy.testing import assert_allclose

import cudasim

cudasim.simulator_or_skip()

from solver.ibm.ibm import IBM  # noqa: E402
from solver.lbm import geometry  # noqa: E402
from solver.particles import rigid  # noqa: E402
from solver.run.suspension import Suspension  # noqa: E402


def _coupled(fl, steps=2):
    nodes = fl.fluid_nodes
    rng = np.random.default_rng(5)
    fl.initialise(1.0 + 0.005 * rng.standard_normal(nodes.size), 0.005 * rng.standard_normal((3, nodes.size)))
    a = 2.0
    agg = rigid.Agglomerates.create("doublet", [[0.6, 5.2, 4.4]], rigid.quat_from_axis([1.0, 0.3, 0.2]), a, 1.5,
                                    Lx=fl.geometry.nx, v=[[2e-3, -1e-3, 5e-4]], omega=[[1e-4, 2e-4, -1e-4]])
    susp = Suspension(fl, agg, IBM(fl, a))
    susp.F_ext = np.array([[1e-3, 0.0, -5e-4]])
    susp.T_ext = np.zeros((1, 3))
    out = []
    for _ in range(steps):
        susp.step()
        out.append(dict(Fh=susp.Fh.copy(), Th=susp.Th.copy(), x=agg.x.copy(), v=agg.v.copy(), w=agg.omega.copy()))
    out.append(dict(f=np.array(fl.host_populations(), dtype=np.float64)))
    return out


def test_coupled_steps_with_the_device_fluid_match_the_cpu():
    geo = geometry.Geometry(10, 10, 9, (True, False, False))
    cpu, dev = cudasim.pair(geo, nu=0.4, force=(1e-5, 0.0, 0.0))
    ref, got = _coupled(cpu), _coupled(dev)
    live = cudasim.live(cpu)
    for r, g in zip(ref, got):
        for k in r:
            y, v = r[k], g[k]
            if k == "f":
                y, v = y[live], v[live]
            assert_allclose(v, y, rtol=0, atol=1e-10 * np.abs(y).max(), err_msg=k)
    assert np.abs(ref[0]["Fh"]).max() > 1e-4  # the spheres were forced
