"""The thread count changes no result: the fluid step with forcing, a coupled step of a few
agglomerates and the particle interactions give bitwise the same numbers at 1 and at 2 numba
threads (fixture ``same_at_1_and_2_threads`` of conftest.py). The scenes are the small ones of
the unit tests, imported from them."""
import numpy as np

from solver.run import suspension
from solver.ibm.ibm import IBM
from solver.lbm import geometry
from solver.lbm import lattice
from solver.particles import interactions
from solver.particles.lubrication import RigidBodies

from tests.lbm.test_fluid import _random_runs, make
from tests.ibm.test_ibm import _scene_bodies, _scene_fluids
from tests.particles.test_interactions import H, L, UTAU, lattice_params
from tests.particles.test_interactions import channel  # noqa: F401  (a fixture)


def test_fluid_step_with_forcing(same_at_1_and_2_threads):
    """Fused stream-collide with a ridge, a dense force field on even steps and a force read on
    random x-runs on odd steps (the IBM's way), from perturbed populations."""
    def run():
        fl = make(40, 9, 11, nu=0.7, force=(2e-5, -1e-5, 5e-6), ridge=geometry.Ridge(3, 5, 9))
        rng = np.random.default_rng(12)
        nodes = fl.fluid_nodes
        fl.set_populations(nodes, lattice.w[:, None] * (1 + 0.05 * rng.standard_normal((19, nodes.size))))
        for n in range(6):
            runs, mask = _random_runs(fl, rng, 30)
            F = np.zeros((3, fl.N))
            F[:, mask] = 1e-4 * rng.standard_normal((3, int(mask.sum())))
            if n % 2:
                fl.step(F, runs)
            else:
                fl.step(F)
        return fl.f.copy()
    f = same_at_1_and_2_threads(run)
    assert np.all(np.isfinite(f))


def _coupled_run(broken=False):
    """Suspension.step (IBM coupled to the rigid bodies, interactions and sub-steps) over 3 steps
    on the golden-regression scene stretched along x, with the IBM's parallel marker path forced;
    ``broken``: the quadruplet and the triplet broken into parts whose spheres are not consecutive
    (bodies ``order[first[a]:first[a + 1]]``), every cluster on the owner-computes path; the parts
    meet at gap 0 with the ordinary spring (eq. A4), so the step takes its trial step."""
    (fl,) = _scene_fluids((True, False, False), None, n=1, nx=78)
    bodies = _scene_bodies(2.5, stretch=3.0)
    ib = IBM(fl, 2.5)
    ib.SERIAL_MARKERS = 0  # the parallel path even on this small case
    params = interactions.InteractionParams(a=2.5, mu=0.4, u_tau=1e-3, rho_s=1.5, lubrication_wall=True)
    inter = interactions.Interactions(params, interactions.ContactGeometry.from_lattice(fl.geometry))
    if broken:
        bodies.split(0, [[0, 2], [1, 3]])
        bodies.split(3, [[7, 9], [8]])
        ib.SPLIT_SHARE = 0.0
    sp = suspension.Suspension(fl, bodies, ib, inter, steps_per_contact=20)
    out = []
    for _ in range(3):
        sp.step()
        out.append((sp.Fh.copy(), sp.Th.copy(), sp.f_soft.copy(), sp.f_lub.copy()))
    b = sp.bodies
    return dict(steps=out, f=fl.f.copy(), x=b.x.copy(), v=b.v.copy(), q=b.q.copy(), L=b.L.copy(),
                clusters=ib.n_clusters, walls=inter.wall_list.copy())


def test_coupled_step_of_a_few_agglomerates(same_at_1_and_2_threads):
    res = same_at_1_and_2_threads(_coupled_run)
    assert res["clusters"] >= 2  # more than one cluster of spheres to share out between threads
    assert np.abs(res["steps"][-1][0]).max() > 0


def test_coupled_step_with_broken_agglomerates(same_at_1_and_2_threads):
    res = same_at_1_and_2_threads(lambda: _coupled_run(broken=True))
    assert np.isfinite(res["steps"][-1][0]).all() and np.abs(res["steps"][-1][0]).max() > 0


def test_interactions(same_at_1_and_2_threads, channel):  # noqa: F811
    """Soft-sphere and lubrication forces (eqs A3, A4) and one implicit lubrication sweep of a
    dense random suspension of doublets in the channel."""
    P = lattice_params(lubrication_wall=True)
    rng = np.random.default_rng(5)
    n = 160
    pos = np.column_stack([rng.random(n) * L, P.a + rng.random(n) * (H - 2 * P.a),
                           P.a + rng.random(n) * (H - 2 * P.a)])
    vel = rng.standard_normal((n, 3)) * UTAU
    agg = np.arange(n, dtype=np.int64) // 2

    def run():
        inter = interactions.Interactions(P, channel)
        fs, fl = np.empty((n, 3)), np.empty((n, 3))
        st = inter.forces(pos, vel, agg, fs, fl)
        nagg = n // 2
        v, w, J = vel[0::2].copy(), 1e-3 * vel[1::2], np.zeros((n, 3))
        arm = pos - np.repeat(0.5 * (pos[0::2] + pos[1::2]), 2, axis=0)
        links = inter.implicit_lubrication(1.0, pos, agg, arm, RigidBodies(v, w, np.ones(nagg), np.tile(np.eye(3), (nagg, 1, 1))), J)
        return fs, fl, v, w, J, links, (st.n_contacts_ss, st.n_contacts_sw, st.n_lub_ss, st.n_lub_sw)
    fs, fl, v, w, J, links, counts = same_at_1_and_2_threads(run)
    assert links > 0 and counts[0] > 0 and counts[2] > 0 and np.abs(J).max() > 0
