"""Stencils kept between steps (``IBM(refresh=...)``): a step that reuses a sphere's stencils,
inner cells and cross entries gives what a fresh setup at the sphere's reference position gives;
the reference moves with the agglomerate only when it has moved more than ``refresh``; results do
not depend on the thread count or on a restart from the saved state."""
import numba
import numpy as np
import pytest
from numpy.testing import assert_allclose

from solver.ibm.ibm import IBM, IBMError
from tests.ibm.test_ibm import _scene_bodies, _scene_fluids

A = 2.5
REFRESH = 0.025
#: agglomerate velocities (lattice units per step): each crosses REFRESH every 1-4 steps
V = np.array([[0.012, 0.002, -0.003], [-0.004, 0.009, 0.0], [0.007, -0.006, 0.004], [0.0, 0.0, 0.0065]])


class AtPositions:
    """The agglomerates ``agg`` as :meth:`IBM.forces_for` sees them, with sphere centres ``r``."""

    def __init__(self, agg, r):
        self._agg, self.r = agg, r

    def __getattr__(self, name):
        return getattr(self._agg, name)


def _moving_scene(ridge=None):
    fls = _scene_fluids((True, False, False), ridge, n=2)
    agg = _scene_bodies(A)
    agg.v[:] = V
    return fls, agg


def _close(x, y, what):
    assert_allclose(x, y, rtol=0, atol=1e-10 * (np.abs(y).max() + 1e-30), err_msg=what)


@pytest.mark.parametrize("ridge", [None, (3, 5, 12)])
def test_reused_stencils_give_a_fresh_setup_at_the_reference_positions(ridge):
    """Free agglomerates crossing ``refresh`` at different steps (touching spheres, walls, the
    periodic wrap, a ridge): each step's loads, node force field and end-of-step velocities with
    kept stencils equal those of an exact IBM (refresh 0) given the reference positions, to
    round-off (the marker density is summed in another order), over 10 steps of both fluids."""
    from solver.lbm.geometry import Ridge

    (fa, fb), agg = _moving_scene(None if ridge is None else Ridge(*ridge))
    ia, ib = IBM(fa, A, refresh=REFRESH), IBM(fb, A)
    F_o = np.full((4, 3), 1e-4)
    reused = 0
    c_prev = None
    for step in range(10):
        fa.prepare()
        fb.prepare()
        Fa, Ta = ia.forces_for(agg, F_o, None)
        c_ref = ia._c_ref.copy()
        Fb, Tb = ib.forces_for(AtPositions(agg, c_ref), F_o, None)
        # the reference follows an agglomerate only once one of its spheres moved > refresh
        assert np.all(np.linalg.norm(agg.r - c_ref, axis=1) <= REFRESH + 1e-12)
        if c_prev is not None:
            moved = np.any(c_ref != c_prev, axis=1)
            for a in range(agg.n):
                s = slice(agg.first[a], agg.first[a + 1])
                assert moved[s].all() or not moved[s].any()
            reused += int((~moved).sum())
        c_prev = c_ref
        _close(Fa, Fb, f"F step {step}")
        _close(Ta, Tb, f"T step {step}")
        _close(ia.force, ib.force, f"force field step {step}")
        _close(ia.v_end, ib.v_end, f"v_end step {step}")
        _close(ia.P_inner, ib.P_inner, f"P_inner step {step}")
        F, T = agg.loads(Fa, Ta)
        agg.advance(F + F_o, T, 1.0)
        fa.step(ia.force, ia.forced_runs)
        fb.step(ib.force, ib.forced_runs)
        ia.clear()
        ib.clear()
    assert reused >= 20  # sphere-steps that reused their stencils
    assert ia.n_full < agg.r.shape[0]


def test_prescribed_motion_moves_each_sphere_s_reference_alone():
    (fa, fb), agg = _moving_scene()
    ia, ib = IBM(fa, A, refresh=REFRESH), IBM(fb, A)
    c = agg.r.copy()
    v = np.zeros_like(c)
    v[::2, 0] = 0.011  # every other sphere moves
    w = np.zeros_like(c)
    n_full = []
    for step in range(6):
        fa.prepare()
        fb.prepare()
        Fa, Ta = ia.forces(c, v, w)
        Fb, Tb = ib.forces(ia._c_ref.copy(), v, w)
        _close(Fa, Fb, f"F step {step}")
        _close(Ta, Tb, f"T step {step}")
        assert np.array_equal(ia._c_ref[1::2], agg.r[1::2])  # the resting spheres keep theirs
        n_full.append(ia.n_full)
        fa.step(ia.force, ia.forced_runs)
        fb.step(ib.force, ib.forced_runs)
        ia.clear()
        ib.clear()
        c = c + v
    assert max(n_full[1:]) > 0 and min(n_full[1:]) < c.shape[0]


def _run(fl, agg, ib, steps, out):
    for _ in range(steps):
        fl.prepare()
        F, T = ib.forces_for(agg)
        out.append((F.copy(), T.copy(), ib.force.copy()))
        agg.advance(*agg.loads(F, T), 1.0)
        fl.step(ib.force, ib.forced_runs)
        ib.clear()


def test_restart_from_the_saved_state_is_bitwise_the_same():
    """A run stopped after 4 steps and continued from ``get_state`` (a new IBM, the kept
    stencils set up again from the saved reference positions) gives bitwise the steps of the
    uninterrupted run."""
    (f1, f2), agg1 = _moving_scene()
    _, agg2 = _moving_scene()
    i1 = IBM(f1, A, refresh=REFRESH)
    ref = []
    _run(f1, agg1, i1, 8, ref)
    i2 = IBM(f2, A, refresh=REFRESH)
    got = []
    _run(f2, agg2, i2, 4, got)
    state = {k: (None if v is None else np.array(v)) for k, v in i2.get_state().items()}
    i3 = IBM(f2, A, refresh=REFRESH)
    i3.set_state(state)
    _run(f2, agg2, i3, 4, got)
    for s, ((Fa, Ta, fa), (Fb, Tb, fb)) in enumerate(zip(ref, got)):
        assert np.array_equal(Fa, Fb) and np.array_equal(Ta, Tb) and np.array_equal(fa, fb), s


def test_kept_stencils_do_not_depend_on_the_thread_count():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread only")
    res = []
    old = numba.get_num_threads()
    for nthr in (1, 2):
        numba.set_num_threads(nthr)
        try:
            fls = _scene_fluids((True, False, False), None, n=1, nx=78)
            agg = _scene_bodies(A, stretch=3.0)
            agg.v[:] = V
            ib = IBM(fls[0], A, refresh=REFRESH)
            ib.SERIAL_MARKERS = 0  # the parallel path even on this small case
            out = []
            _run(fls[0], agg, ib, 5, out)
            res.append(out)
        finally:
            numba.set_num_threads(old)
    for (F1, T1, f1), (F2, T2, f2) in zip(*res):
        assert np.array_equal(F1, F2) and np.array_equal(T1, T2) and np.array_equal(f1, f2)


def test_refresh_is_checked():
    (fl, _), _ = _moving_scene()
    for bad in (-0.1, 0.6):
        with pytest.raises(IBMError, match=r"ibm.refresh = .* outside the allowed range \[0, 0.5\]"):
            IBM(fl, A, refresh=bad)
