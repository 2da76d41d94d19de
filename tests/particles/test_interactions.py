"""Force laws (eqs A3, A4 of the seed), wall geometry, implicit lubrication and neighbour search."""
import math

import numpy as np
import pytest

from solver.particles import interactions as it
from solver.particles.interactions import ContactGeometry, InteractionParams, Interactions
from solver.particles.lubrication import RigidBodies

A = 6.0
NU = 1.61377
UTAU = 0.034965
RHO_S = 2.5
L, H = 120.0, 60.0


def lattice_params(**kw):
    return InteractionParams(a=A, mu=NU, u_tau=UTAU, rho_s=RHO_S, **kw)


@pytest.fixture(scope="module")
def P():
    return lattice_params()


@pytest.fixture(scope="module")
def channel():
    return ContactGeometry.channel(L, H)


def evaluate(params, geometry, pos, vel=None, agg=None, explicit_lubrication=True):
    pos = np.array(pos, dtype=np.float64).reshape(-1, 3)
    n = pos.shape[0]
    vel = np.zeros((n, 3)) if vel is None else np.array(vel, dtype=np.float64).reshape(n, 3)
    agg = np.arange(n, dtype=np.int64) if agg is None else np.array(agg, dtype=np.int64)
    inter = Interactions(params, geometry)
    fs = np.empty((n, 3))
    fl = np.empty((n, 3))
    st = inter.forces(pos, vel, agg, fs, fl, explicit_lubrication=explicit_lubrication)
    return fs, fl, st, inter


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def lub_formula(C, mu, a, s, s0, delta, u12, n):
    se = max(s, delta)
    return -C * mu * a * a * np.dot(u12, n) * (1.0 / se - 1.0 / s0) * n


# ---------------------------------------------------------------------------------------------
# parameters in lattice units (physics sheet section 5)
# ---------------------------------------------------------------------------------------------
def test_lattice_parameters(P):
    assert P.m0 == pytest.approx(2261.95, rel=1e-5)
    assert P.k == pytest.approx(256.05, rel=1e-4)
    assert P.c_lub == pytest.approx(273.77, rel=1e-4)
    assert lattice_params(prefactor="seed").c_lub == pytest.approx(547.54, rel=1e-4)
    assert P.c_lub_wall == pytest.approx(1095.1, rel=1e-4)
    assert P.contact_half_period_ss == pytest.approx(6.6, abs=0.05)
    assert P.contact_half_period_sw == pytest.approx(9.3, abs=0.05)
    assert P.explicit_lubrication_critical_gap() == pytest.approx(0.110, abs=0.002)
    assert lattice_params(prefactor="seed").explicit_lubrication_critical_gap() == pytest.approx(0.201, abs=0.002)
    assert P.explicit_lubrication_critical_gap(wall=True) == pytest.approx(0.201, abs=0.002)
    assert P.substeps(1.0, 20) == math.ceil(20 / P.contact_half_period_ss)
    with pytest.raises(ValueError):
        lattice_params(prefactor="bogus")


# ---------------------------------------------------------------------------------------------
# lubrication, eq. A3
# ---------------------------------------------------------------------------------------------
LUB_ONLY = dict(soft_sphere=False, soft_sphere_wall=False)


@pytest.mark.parametrize("gap_over_a", [0.001, 0.01, 0.05, 0.1, 0.19])
def test_lubrication_value(channel, gap_over_a):
    P = lattice_params(**LUB_ONLY)
    rng = np.random.default_rng(3)
    n = unit(rng.standard_normal(3))
    s = gap_over_a * A
    r2 = np.array([60.0, 30.0, 30.0])
    r1 = r2 + (2 * A + s) * n
    vel = rng.standard_normal((2, 3)) * UTAU
    fs, fl, st, _ = evaluate(P, channel, [r1, r2], vel)
    expect = lub_formula(1.5 * math.pi, NU, A, s, 0.2 * A, 2e-4 * A, vel[0] - vel[1], n)
    np.testing.assert_allclose(fl[0], expect, rtol=1e-10, atol=0)
    np.testing.assert_allclose(fl[1], -fl[0], rtol=1e-14)
    assert np.all(fs == 0.0)
    assert st.n_lub_ss == 1
    # radial: no component perpendicular to the line of centres
    assert np.linalg.norm(np.cross(fl[0], n)) < 1e-12 * np.linalg.norm(fl[0])


def test_lubrication_opposes_approach(channel):
    P = lattice_params(**LUB_ONLY)
    s = 0.05 * A
    pos = [[60.0, 30, 30], [60.0 + 2 * A + s, 30, 30]]
    vel = [[UTAU, 0, 0], [0, 0, 0]]            # sphere 0 moves towards sphere 1
    _, fl, _, _ = evaluate(P, channel, pos, vel)
    assert fl[0, 0] < 0 and fl[1, 0] > 0          # resists the approach
    _, fl2, _, _ = evaluate(P, channel, pos, [[0, UTAU, 0], [0, 0, 0]])
    assert np.all(fl2 == 0.0)                    # purely tangential motion: no radial force


def test_lubrication_continuous_at_cutoff_and_zero_beyond(channel):
    P = lattice_params(**LUB_ONLY)
    s0 = P.s0
    vel = [[UTAU, 0, 0], [-UTAU, 0, 0]]
    f = []
    for s in (s0 * (1 - 1e-6), s0 * (1 - 1e-3), s0, s0 * 1.01, 0.5 * A):
        _, fl, _, _ = evaluate(P, channel, [[40.0, 30, 30], [40.0 + 2 * A + s, 30, 30]], vel)
        f.append(abs(fl[0, 0]))
    scale = P.c_lub * 2 * UTAU / s0   # force scale near the cut-off
    assert f[0] < 2e-6 * scale and f[1] < 2e-3 * scale and f[1] > f[0] > 0
    assert f[2] == 0.0 and f[3] == 0.0 and f[4] == 0.0


def test_lubrication_saturates_below_delta(channel):
    P = lattice_params(**LUB_ONLY)
    vel = [[UTAU, 0, 0], [0, 0, 0]]
    out = []
    for s in (P.delta, 0.5 * P.delta, 1e-3 * P.delta, -0.01 * A):
        _, fl, _, _ = evaluate(P, channel, [[40.0, 30, 30], [40.0 + 2 * A + s, 30, 30]], vel)
        out.append(fl[0, 0])
    np.testing.assert_allclose(out, out[0], rtol=1e-12)
    expect = -P.c_lub * UTAU * (1 / P.delta - 1 / P.s0)
    assert out[0] == pytest.approx(expect, rel=1e-12)


def test_seed_prefactor_is_twice_classical(channel):
    rng = np.random.default_rng(5)
    pos = np.array([[50.0, 30, 30], [50.0, 30, 30]])
    pos[1] += (2 * A + 0.03 * A) * unit(rng.standard_normal(3))
    vel = rng.standard_normal((2, 3)) * UTAU
    _, fc, _, _ = evaluate(lattice_params(**LUB_ONLY), channel, pos, vel)
    _, fseed, _, _ = evaluate(lattice_params(prefactor="seed", **LUB_ONLY), channel, pos, vel)
    np.testing.assert_allclose(fseed, 2.0 * fc, rtol=1e-14)


def test_no_interaction_within_one_agglomerate(channel):
    P = lattice_params()
    pos = [[50.0, 30, 30], [50.0 + 2 * A - 0.01 * A, 30, 30], [50.0 + 4 * A + 0.05 * A, 30, 30]]
    vel = [[UTAU, 0, 0], [0, 0, 0], [-UTAU, 0, 0]]
    fs, fl, st, inter = evaluate(P, channel, pos, vel, agg=[0, 0, 0])
    assert inter.pairs.shape[0] == 0
    assert np.all(fs == 0) and np.all(fl == 0) and st.n_contacts_ss == 0
    # spheres 1 and 2 in different agglomerates do interact
    fs, fl, st, inter = evaluate(P, channel, pos, vel, agg=[0, 0, 1])
    assert [tuple(p) for p in inter.pairs] == [(1, 2)]
    assert np.all(fl[0] == 0) and fl[1, 0] != 0 and fl[1, 0] == -fl[2, 0]


def test_wall_lubrication(channel):
    P = lattice_params(lubrication_wall=True, **LUB_ONLY)
    s = 0.02 * A
    u = np.array([0.3, -1.0, 0.2]) * UTAU            # approaching the y = 0 wall
    _, fl, st, _ = evaluate(P, channel, [[30.0, A + s, 30]], [u])
    expect = lub_formula(6 * math.pi, NU, A, s, P.s0, P.delta, u, np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(fl[0], expect, rtol=1e-12)
    assert st.n_lub_sw == 1
    _, fl, _, _ = evaluate(lattice_params(**LUB_ONLY), channel, [[30.0, A + s, 30]], [u])
    assert np.all(fl == 0)                            # off by default


# ---------------------------------------------------------------------------------------------
# implicit lubrication
# ---------------------------------------------------------------------------------------------
def single_sphere_bodies(n, P):
    I0 = 0.4 * P.m0 * A * A
    inv_mass = np.full(n, 1.0 / P.m0)
    inv_inertia = np.repeat(np.eye(3)[None] / I0, n, axis=0)
    return inv_mass, inv_inertia, np.zeros((n, 3))


def implicit_step(inter, pos, agg, arm, bodies, dt=1.0, n_sweeps=1, scheme="frozen-gap"):
    """``bodies``: (v, w, inv_mass, inv_inertia) of the agglomerates (velocities updated in place)."""
    J = np.zeros((len(pos), 3))
    nl = inter.implicit_lubrication(dt, pos, agg, arm, RigidBodies(*bodies), J, n_sweeps, scheme)
    return nl, J


def test_implicit_lubrication_stable_where_explicit_is_not(channel):
    P = lattice_params(**LUB_ONLY)
    s = 0.5 * P.delta                                      # saturated gap
    pos = np.array([[50.0, 30, 30], [50.0 + 2 * A + s, 30, 30]])
    agg = np.arange(2)
    v0 = np.array([[UTAU, 0, 0], [-UTAU, 0, 0]])
    g0 = (v0[0] - v0[1]) @ np.array([-1.0, 0, 0])          # n = (r1 - r2)/|r1 - r2| = -x
    zeta = P.c_lub * (1 / P.delta - 1 / P.s0)
    W = 2.0 / P.m0
    assert zeta * W > 100                                   # very stiff at dt = 1
    # explicit Euler, dt = 1: sign reversal and growth of the relative velocity
    _, fl, _, _ = evaluate(P, channel, pos, v0)
    v_exp = v0 + fl / P.m0
    g_exp = (v_exp[0] - v_exp[1]) @ np.array([-1.0, 0, 0])
    assert g_exp / g0 == pytest.approx(1 - zeta * W, rel=1e-10)
    assert g_exp / g0 < -1.0
    # implicit (backward Euler), dt = 1: same sign, decays as 1/(1 + zeta W dt); in the saturated
    # range both schemes coincide (constant damping)
    for scheme in ("frozen-gap", "gap-integral"):
        inter = Interactions(P, channel)
        inv_mass, inv_inertia, arm = single_sphere_bodies(2, P)
        v = v0.copy()
        w = np.zeros((2, 3))
        g_hist = [g0]
        for _ in range(5):
            nl, J = implicit_step(inter, pos, agg, arm, (v, w, inv_mass, inv_inertia), scheme=scheme)
            assert nl == 1
            g_hist.append((v[0] - v[1]) @ np.array([-1.0, 0, 0]))
        g_hist = np.array(g_hist)
        np.testing.assert_allclose(g_hist[1:] / g_hist[:-1], 1 / (1 + zeta * W), rtol=1e-10)
        assert g0 < 0 and np.all(g_hist < 0)                     # approaching, and stays so
        assert np.all(np.abs(np.diff(g_hist)) <= np.abs(g_hist[:-1]))   # no overshoot
        np.testing.assert_allclose(v.sum(axis=0), v0.sum(axis=0), atol=1e-15)   # momentum
        assert np.all(w == 0)


def test_implicit_matches_explicit_when_soft(channel):
    P = lattice_params(**LUB_ONLY)
    s = 0.15 * A
    pos = np.array([[50.0, 30, 30], [50.0 + 2 * A + s, 30, 30]])
    v0 = np.array([[UTAU, 0.01, 0], [-UTAU, 0, 0.02]])
    dt = 0.01
    _, fl, _, _ = evaluate(P, channel, pos, v0)
    zdtW = P.c_lub * (1 / s - 1 / P.s0) * dt * 2 / P.m0
    for scheme, rtol in (("frozen-gap", 2 * zdtW), ("gap-integral", 2e-3)):
        inter = Interactions(P, channel)
        inv_mass, inv_inertia, arm = single_sphere_bodies(2, P)
        v = v0.copy()
        _, J = implicit_step(inter, pos, np.arange(2), arm, (v, np.zeros((2, 3)), inv_mass, inv_inertia), dt,
                             scheme=scheme)
        np.testing.assert_allclose(J / dt, fl, rtol=rtol)
        np.testing.assert_allclose(v, v0 + J / P.m0, rtol=1e-14)


def doublets_state(P, gap):
    """Two doublets (agglomerates 0 and 1), sphere 1 of A facing sphere 2 of B at the given gap,
    with lever arms not along the line of centres and some spin."""
    m = 2 * P.m0
    I0 = 0.4 * P.m0 * A * A
    eA = unit([1.0, 0.4, 0.3])
    eB = unit([0.2, 1.0, -0.5])
    n = unit([1.0, 0.2, -0.1])                      # from sphere 2 (B) to sphere 1 (A)
    r2 = np.array([60.0, 30.0, 30.0])
    r1 = r2 + (2 * A + gap) * n
    xA = r1 + A * eA                                # sphere 1 = xA - A eA, sphere 0 = xA + A eA
    xB = r2 - A * eB                                # sphere 2 = xB + A eB, sphere 3 = xB - A eB
    pos = np.array([xA + A * eA, r1, r2, xB - A * eB])
    arm = pos - np.array([xA, xA, xB, xB])
    agg = np.array([0, 0, 1, 1])
    Iw = []
    for b in (0, 1):
        d = arm[agg == b]
        I = sum(I0 * np.eye(3) + P.m0 * (di @ di * np.eye(3) - np.outer(di, di)) for di in d)
        Iw.append(I)
    Iw = np.array(Iw)
    inv_inertia = np.linalg.inv(Iw)
    inv_mass = np.array([1 / m, 1 / m])
    v = np.array([[-UTAU, 0.2 * UTAU, 0], [0.5 * UTAU, 0, 0.1 * UTAU]])
    w = np.array([[0, 0, 1e-3], [2e-4, -1e-3, 0]])
    return pos, arm, agg, np.array([xA, xB]), v, w, Iw, inv_mass, inv_inertia, n


def test_implicit_lubrication_rigid_bodies(channel):
    P = lattice_params(**LUB_ONLY)
    pos, arm, agg, xc, v, w, Iw, inv_mass, inv_inertia, n = doublets_state(P, 0.5 * P.delta)
    inter = Interactions(P, channel)
    v0, w0 = v.copy(), w.copy()

    def g_of(v, w):
        u1 = v[0] + np.cross(w[0], arm[1])
        u2 = v[1] + np.cross(w[1], arm[2])
        return (u1 - u2) @ n

    def momenta(v, w):
        m = 1 / inv_mass
        p = (m[:, None] * v).sum(0)
        Lang = sum(m[b] * np.cross(xc[b], v[b]) + Iw[b] @ w[b] for b in (0, 1))
        return p, Lang

    nl, J = implicit_step(inter, pos, agg, arm, (v, w, inv_mass, inv_inertia))
    assert nl == 1
    W = sum(inv_mass[b] + np.cross(d, n) @ inv_inertia[b] @ np.cross(d, n) for b, d in ((0, arm[1]), (1, arm[2])))
    assert W > inv_mass.sum() * 1.05                     # rotation matters here
    zeta = P.c_lub * (1 / P.delta - 1 / P.s0)
    g0 = g_of(v0, w0)
    assert g_of(v, w) == pytest.approx(g0 / (1 + zeta * W), rel=1e-9)
    p0, L0 = momenta(v0, w0)
    p1, L1 = momenta(v, w)
    np.testing.assert_allclose(p1, p0, atol=1e-14)
    np.testing.assert_allclose(L1, L0, rtol=1e-12, atol=1e-12 * np.abs(L0).max())
    # impulses sit on the two facing spheres only, equal and opposite, radial
    assert np.all(J[[0, 3]] == 0)
    np.testing.assert_allclose(J[1], -J[2], rtol=1e-14)
    assert np.linalg.norm(np.cross(J[1], n)) < 1e-12 * np.linalg.norm(J[1])
    # gap-integral scheme at a larger gap: sign kept, momenta conserved
    pos, arm, agg, xc, v, w, Iw, inv_mass, inv_inertia, n = doublets_state(P, 0.02 * A)
    v0, w0 = v.copy(), w.copy()
    nl, J = implicit_step(inter, pos, agg, arm, (v, w, inv_mass, inv_inertia), scheme="gap-integral")
    assert nl == 1
    assert g_of(v0, w0) < 0 and g_of(v0, w0) < g_of(v, w) < 0
    p0, L0 = momenta(v0, w0)
    p1, L1 = momenta(v, w)
    np.testing.assert_allclose(p1, p0, atol=1e-14)
    np.testing.assert_allclose(L1, L0, rtol=1e-12, atol=1e-12 * np.abs(L0).max())


def test_implicit_gauss_seidel_converges_to_coupled_solution(channel):
    """Three single spheres in a row, two stiff links: many sweeps reproduce the coupled
    backward-Euler solution (M + dt sum zeta n n^T) v = M v*."""
    P = lattice_params(**LUB_ONLY)
    gaps = (0.01 * A, 0.003 * A)
    x = [40.0, 40.0 + 2 * A + gaps[0], 40.0 + 4 * A + gaps[0] + gaps[1]]
    pos = np.array([[xi, 30.0, 30.0] for xi in x])
    v0 = np.array([[UTAU, 0, 0], [0, 0.1 * UTAU, 0], [-2 * UTAU, 0, 0]])
    dt = 1.0
    inter = Interactions(P, channel)
    inv_mass, inv_inertia, arm = single_sphere_bodies(3, P)
    # coupled reference, x-components only (the links are along x)
    zeta = [P.c_lub * (1 / g - 1 / P.s0) for g in gaps]
    M = np.diag([P.m0] * 3)
    K = np.zeros((3, 3))
    for l, (i, j) in enumerate(((0, 1), (1, 2))):
        e = np.zeros(3)
        e[i], e[j] = 1, -1
        K += zeta[l] * np.outer(e, e)
    vx_ref = np.linalg.solve(M + dt * K, M @ v0[:, 0])
    v = v0.copy()
    implicit_step(inter, pos, np.arange(3), arm, (v, np.zeros((3, 3)), inv_mass, inv_inertia), dt, n_sweeps=200)
    np.testing.assert_allclose(v[:, 0], vx_ref, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(v[:, 1:], v0[:, 1:], atol=1e-15)
    # a single sweep is already stable: relative velocities keep their signs
    v1 = v0.copy()
    implicit_step(inter, pos, np.arange(3), arm, (v1, np.zeros((3, 3)), inv_mass, inv_inertia), dt, n_sweeps=1)
    assert np.all(np.sign(np.diff(v1[:, 0])) == np.sign(np.diff(v0[:, 0])))


def test_lubrication_potential_and_increment(P):
    """Phi' = 1/s_e - 1/s0 below s0 and 0 above; the increment equals Phi(s + ds) - Phi(s) across
    the saturated, middle and outer ranges."""
    rng = np.random.default_rng(4)
    s0, d = P.s0, P.delta
    for s in (0.3 * d, 2 * d, 0.05 * s0, 0.9 * s0, 1.5 * s0):
        h = 1e-7 * s
        num = (it.lubrication_potential(s + h, s0, d) - it.lubrication_potential(s - h, s0, d)) / (2 * h)
        expect = 0.0 if s >= s0 else 1 / max(s, d) - 1 / s0
        assert num == pytest.approx(expect, rel=1e-5, abs=1e-6)
    for _ in range(200):
        s1, s2 = rng.uniform(-0.5 * d, 1.3 * s0, 2)
        inc = it.lubrication_increment(s1, s2 - s1, s0, d)
        ref = it.lubrication_potential(s2, s0, d) - it.lubrication_potential(s1, s0, d)
        assert inc == pytest.approx(ref, rel=1e-9, abs=1e-12)


def lubricated_approach(P, geometry, g0, dt, mode, n_steps=400):
    """Two single spheres approaching head-on (relative speed g0) with lubrication only; returns the
    gap history and whether the relative velocity ever reversed."""
    pos = np.array([[50.0, 30, 30], [50.0 + 2 * A + 1.5 * P.s0, 30, 30]])
    vel = np.array([[0.5 * g0, 0, 0], [-0.5 * g0, 0, 0]])
    inter = Interactions(P, geometry)
    inv_mass, inv_inertia, arm = single_sphere_bodies(2, P)
    fs, fl = np.zeros((2, 3)), np.zeros((2, 3))
    gaps, reversed_ = [], False
    for _ in range(n_steps):
        if mode == "explicit":
            inter.forces(pos, vel, np.arange(2), fs, fl)
            vel += dt * fl / P.m0
        else:
            implicit_step(inter, pos, np.arange(2), arm, (vel, np.zeros((2, 3)), inv_mass, inv_inertia), dt,
                          scheme=mode)
        pos += dt * vel
        gaps.append(pos[1, 0] - pos[0, 0] - 2 * A)
        reversed_ |= vel[0, 0] - vel[1, 0] < -1e-12 * abs(g0)
    return np.array(gaps), reversed_


def stopping_gap(P, g0):
    """Gap where the lubrication impulse has absorbed the relative speed g0 of two single spheres:
    (C mu a^2 / m_red) (Phi(s0) - Phi(s*)) = g0, solved by bisection."""
    f = lambda s: P.c_lub / (0.5 * P.m0) * (it.lubrication_potential(P.s0, P.s0, P.delta)
                                             - it.lubrication_potential(s, P.s0, P.delta)) - g0
    lo, hi = P.delta, P.s0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("speed", [10, 20])
def test_lubricated_approach_at_dt_1(channel, speed):
    """A pair driven together at 10 or 20 u_tau stops at the gap s* where the lubrication impulse
    has taken up its relative momentum. Gap-integral scheme: s* at dt = 1; explicit Euler needs
    small steps and reverses (blows up) at dt = 1 when s* is below the critical gap; frozen-gap
    implicit is stable but overshoots when the sphere moves by more than the gap per step."""
    P = lattice_params(**LUB_ONLY)
    g0 = speed * UTAU
    s_star = stopping_gap(P, g0)
    gi, rev_gi = lubricated_approach(P, channel, g0, 1.0, "gap-integral")
    assert not rev_gi and np.all(np.diff(gi) <= 1e-12)
    assert gi[-1] == pytest.approx(s_star, rel=1e-6) and gi.min() >= s_star * (1 - 1e-9)
    # explicit Euler converges to s* at first order in dt
    ex2, _ = lubricated_approach(P, channel, g0, 0.02, "explicit", n_steps=1500)
    ex, rev_ex = lubricated_approach(P, channel, g0, 0.01, "explicit", n_steps=3000)
    err2, err1 = abs(ex2[-1] / s_star - 1), abs(ex[-1] / s_star - 1)
    assert not rev_ex and err1 < 0.05 and err1 < 0.6 * err2
    fz, rev_fz = lubricated_approach(P, channel, g0, 1.0, "frozen-gap")
    assert not rev_fz
    print(f"\n[lubricated approach {speed} u_tau] s* = {s_star:.4f} lu; gap-integral dt=1: {gi[-1]:.4f}; "
          f"explicit dt=0.01: {ex[-1]:.4f}; frozen-gap dt=1: {fz[-1]:.4f}")
    if s_star < P.explicit_lubrication_critical_gap():
        _, rev = lubricated_approach(P, channel, g0, 1.0, "explicit", n_steps=20)
        assert rev
        assert fz[-1] < 0.8 * s_star          # documented shortcoming of the frozen gap


@pytest.mark.parametrize("scheme", ["frozen-gap", "gap-integral"])
def test_implicit_wall_lubrication(channel, scheme):
    """A sphere driven into the z = 0 wall at 10 u_tau, dt = 1: stable for both schemes; the
    gap-integral scheme stops it at the gap where 6 pi mu a^2 (Phi(s0) - Phi(s*)) = m0 u."""
    P = lattice_params(lubrication_wall=True, **LUB_ONLY)
    u0 = 10 * UTAU
    pos = np.array([[30.0, 30.0, A + 1.5 * P.s0]])
    vel = np.array([[0.2 * UTAU, 0.0, -u0]])
    inter = Interactions(P, channel)
    inv_mass, inv_inertia, arm = single_sphere_bodies(1, P)
    gaps = []
    for _ in range(300):
        nl, J = implicit_step(inter, pos, np.zeros(1, np.int64), arm, (vel, np.zeros((1, 3)), inv_mass,
                              inv_inertia), 1.0, scheme=scheme)
        pos += vel
        gaps.append(pos[0, 2] - A)
        assert vel[0, 2] <= 1e-12 * u0 and nl <= 1
    assert vel[0, 0] == 0.2 * UTAU                      # radial only: no tangential damping
    f = lambda x: P.c_lub_wall / P.m0 * it.lubrication_increment(x, P.s0 - x, P.s0, P.delta) - u0
    lo, hi = P.delta, P.s0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    if scheme == "gap-integral":
        assert gaps[-1] == pytest.approx(lo, rel=1e-6)
    else:
        assert gaps[-1] > -P.a                            # finite, bounded


# ---------------------------------------------------------------------------------------------
# soft sphere, eq. A4
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("gap_over_a", [0.014, 0.005, 0.0, -0.004])
def test_soft_sphere_pair(channel, P, gap_over_a):
    s = gap_over_a * A
    n = unit([0.3, -0.5, 0.8])
    r2 = np.array([60.0, 30, 30])
    pos = [r2 + (2 * A + s) * n, r2]
    fs, fl, st, _ = evaluate(lattice_params(lubrication=False), channel, pos)
    np.testing.assert_allclose(fs[0], P.k * (P.delta0_ss - s) * n, rtol=1e-10)
    np.testing.assert_allclose(fs[1], -fs[0], rtol=1e-15)
    assert np.all(fl == 0)
    assert st.n_contacts_ss == 1
    assert st.max_overlap_ss == pytest.approx(max(0.0, -s) / A, abs=1e-15)
    assert st.energy_ss == pytest.approx(0.5 * P.k * (P.delta0_ss - s) ** 2, rel=1e-10)


def test_soft_sphere_off_beyond_delta0(channel, P):
    pos = [[60.0, 30, 30], [60.0 + 2 * A + 1.0001 * P.delta0_ss, 30, 30]]
    fs, _, st, _ = evaluate(P, channel, pos)
    assert np.all(fs == 0) and st.n_contacts_ss == 0


def test_pair_across_periodic_x(channel, P):
    s = 0.5 * P.delta0_ss
    p1 = [1.0, 30.0, 30.0]
    p2 = [L + 1.0 - 2 * A - s, 30.0, 30.0]
    fs, _, st, inter = evaluate(lattice_params(lubrication=False), channel, [p1, p2])
    assert inter.pairs.shape[0] == 1 and st.n_contacts_ss == 1
    np.testing.assert_allclose(fs[0], [P.k * (P.delta0_ss - s), 0, 0], rtol=1e-9)
    np.testing.assert_allclose(fs[1], -fs[0], rtol=1e-15)
    # also with the image position beyond Lx (unwrapped sphere centre)
    fs2, _, _, _ = evaluate(lattice_params(lubrication=False), channel, [[L + 1.0, 30, 30], p2])
    np.testing.assert_allclose(fs2, fs, rtol=1e-9)


# ---------------------------------------------------------------------------------------------
# walls and ridge
# ---------------------------------------------------------------------------------------------
RH, RW = 12.0, 24.0
XC = L / 2


def wall_case(geometry, pos, P=None):
    P = P or lattice_params(lubrication=False)
    fs, _, st, inter = evaluate(P, geometry, [pos])
    return fs[0], st, inter


def spring(P, s):
    return P.k * (P.delta0_sw - s)


@pytest.mark.parametrize("where, pos_fn, normal", [
    ("y-", lambda d: [20.0, d, 30.0], [0, 1, 0]),
    ("y+", lambda d: [20.0, H - d, 30.0], [0, -1, 0]),
    ("z-", lambda d: [20.0, 30.0, d], [0, 0, 1]),
    ("z+", lambda d: [20.0, 30.0, H - d], [0, 0, -1]),
    ("ridge top", lambda d: [XC + 3.0, 30.0, RH + d], [0, 0, 1]),
    ("ridge face x-", lambda d: [XC - RW / 2 - d, 30.0, 9.0], [-1, 0, 0]),
    ("ridge face x+", lambda d: [XC + RW / 2 + d, 30.0, 9.0], [1, 0, 0]),
    ("ridge edge", lambda d: [XC + RW / 2 + d / math.sqrt(2), 30.0, RH + d / math.sqrt(2)], [1, 0, 1]),
    ("ridge edge x-", lambda d: [XC - RW / 2 - d * 0.6, 30.0, RH + d * 0.8], [-0.6, 0, 0.8]),
])
def test_single_wall_contacts(P, where, pos_fn, normal):
    geo = ContactGeometry.channel(L, H, RH, RW)
    s = 0.5 * P.delta0_sw
    f, st, inter = wall_case(geo, pos_fn(A + s))
    np.testing.assert_allclose(f, spring(P, s) * unit(normal), rtol=1e-9, atol=1e-9)
    assert st.n_contacts_sw == 1 and st.max_overlap_sw == 0.0
    # overlap counter
    s = -0.003 * A
    f, st, _ = wall_case(geo, pos_fn(A + s))
    np.testing.assert_allclose(f, spring(P, s) * unit(normal), rtol=1e-9, atol=1e-9)
    assert st.max_overlap_sw == pytest.approx(0.003, rel=1e-9)


def test_ridge_concave_corner_feels_face_and_floor(P):
    geo = ContactGeometry.channel(L, H, RH, RW)
    s = 0.3 * P.delta0_sw
    f, st, inter = wall_case(geo, [XC + RW / 2 + A + s, 30.0, A + s])
    assert st.n_contacts_sw == 2
    np.testing.assert_allclose(f, spring(P, s) * np.array([1.0, 0, 1.0]), rtol=1e-9)
    q = sorted(inter.contacts_sw[1].tolist())
    assert q == [it.SURF_Z0, it.SURF_RIDGE_LO]


def test_ridge_corner_at_side_wall(P):
    """Where the ridge edge meets the side wall y = 0: the wall and the edge push together."""
    geo = ContactGeometry.channel(L, H, RH, RW)
    s = 0.4 * P.delta0_sw
    d = (A + s) / math.sqrt(2)
    f, st, _ = wall_case(geo, [XC - RW / 2 - d, A + s, RH + d])
    assert st.n_contacts_sw == 2
    np.testing.assert_allclose(f, spring(P, s) * (np.array([0, 1.0, 0]) + unit([-1, 0, 1])), rtol=1e-9)


def test_symmetric_ridge_and_hidden_walls(P):
    geo = ContactGeometry.channel(L, H, RH, RW, symmetric=True)
    s = 0.5 * P.delta0_sw
    f, st, _ = wall_case(geo, [XC, 30.0, H - RH - A - s])
    np.testing.assert_allclose(f, spring(P, s) * np.array([0, 0, -1.0]), rtol=1e-9)
    assert st.n_contacts_sw == 1
    # a thin ridge (below the cut-off) hides the floor under it: one contact, not two
    thin = ContactGeometry.channel(L, H, 0.02 * A, RW)
    f, st, _ = wall_case(thin, [XC, 30.0, 0.02 * A + A + s])
    assert st.n_contacts_sw == 1
    np.testing.assert_allclose(f, spring(P, s) * np.array([0, 0, 1.0]), rtol=1e-9)
    # gap table: absent surfaces are +inf
    gaps = Interactions(P, geo).wall_gaps(np.array([[20.0, 30.0, 30.0]]))
    assert np.isinf(gaps[0, it.SURF_X0]) and np.isinf(gaps[0, it.SURF_X1])
    assert gaps[0, it.SURF_Y0] == pytest.approx(30 - A)
    assert gaps[0, it.SURF_RIDGE_LO] == pytest.approx(math.hypot(XC - RW / 2 - 20, 30 - RH) - A)


def test_ridge_across_periodic_x(P):
    geo = ContactGeometry.channel(L, H, RH, 10.0, xc=2.0)       # block spans x in [-3, 7]
    s = 0.5 * P.delta0_sw
    f, st, _ = wall_case(geo, [L - 3.0 - A - s, 30.0, 9.0])
    np.testing.assert_allclose(f, spring(P, s) * np.array([-1.0, 0, 0]), rtol=1e-9, atol=1e-9)
    f, st, _ = wall_case(geo, [L + 0.5, 30.0, RH + A + s])          # over the ridge, beyond Lx
    np.testing.assert_allclose(f, spring(P, s) * np.array([0, 0, 1.0]), rtol=1e-9, atol=1e-9)
    assert st.n_contacts_sw == 1


@pytest.mark.parametrize("axis, side", [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)])
def test_box_walls(P, axis, side):
    box = ContactGeometry.box(50.0, 60.0, 70.0)
    s = 0.25 * P.delta0_sw
    pos = np.array([25.0, 30.0, 35.0])
    Lax = (50.0, 60.0, 70.0)[axis]
    pos[axis] = A + s if side == 0 else Lax - A - s
    f, st, inter = wall_case(box, pos)
    e = np.zeros(3)
    e[axis] = 1.0 if side == 0 else -1.0
    np.testing.assert_allclose(f, spring(P, s) * e, rtol=1e-9)
    assert st.n_contacts_sw == 1 and inter.contacts_sw[1][0] == 2 * axis + side


# ---------------------------------------------------------------------------------------------
# neighbour search
# ---------------------------------------------------------------------------------------------
def brute_pairs(pos, agg, geom, r_list):
    Ls = geom[:3]
    per = geom[3:6] != 0
    d = pos[:, None, :] - pos[None, :, :]
    for ax in range(3):
        if per[ax]:
            d[..., ax] -= Ls[ax] * np.floor(d[..., ax] / Ls[ax] + 0.5)
    r2 = np.sum(d * d, axis=-1)
    i, j = np.nonzero(np.triu(r2 <= r_list ** 2, 1) & (agg[:, None] != agg[None, :]))
    return set(zip(i.tolist(), j.tolist()))


@pytest.mark.parametrize("geometry, n", [
    (ContactGeometry.channel(L, H), 400),
    (ContactGeometry.box(60.0, 45.0, 50.0), 200),
    (ContactGeometry(31.0, 40.0, 45.0, (True, True, False)), 60),     # two cells along x, y
    (ContactGeometry(70.0, 33.0, 100.0, (True, True, True)), 150),
])
def test_cell_list_equals_brute_force(geometry, n):
    rng = np.random.default_rng(11)
    geom = geometry.as_array()
    Ls = geom[:3]
    r_list = 2 * A + 0.2 * A + 0.25 * A
    for trial in range(3):
        pos = rng.random((n, 3)) * Ls
        if trial == 2:                                    # unwrapped / out-of-box positions
            pos += rng.uniform(-1.0, 1.0, (n, 3))
        agg = rng.integers(0, n // 2, n).astype(np.int64)
        pairs = it.build_pair_list(pos, agg, geom, r_list)
        got = set(map(tuple, pairs.tolist()))
        assert len(got) == pairs.shape[0]                 # no duplicates
        assert got == brute_pairs(pos, agg, geom, r_list)
        assert len(got) > 0


def dilute_lattice():
    """Spheres 3a apart in x, well away from walls: nothing in any cut-off."""
    xs = np.arange(10.0, L - 10.0, 3 * A + 4)
    return np.array([[x, H / 2, H / 2] for x in xs])


def test_no_work_when_nothing_is_close(channel):
    P = lattice_params(lubrication_wall=True)
    pos = dilute_lattice()
    n = len(pos)
    inter = Interactions(P, channel)
    fs = np.full((n, 3), np.nan)
    fl = np.full((n, 3), np.nan)
    vel = np.full((n, 3), UTAU)
    for _ in range(3):
        st = inter.forces(pos, vel, np.arange(n), fs, fl)
        nl = inter.implicit_lubrication(1.0, pos, np.arange(n), np.zeros((n, 3)),
                                        RigidBodies(vel.copy(), np.zeros((n, 3)), np.ones(n), np.zeros((n, 3, 3))),
                                        np.zeros((n, 3)))
    assert inter.pairs.shape[0] == 0 and inter.wall_list.shape[0] == 0
    assert inter.n_kernel_calls == 0 and inter.n_builds == 1 and nl == 0
    assert np.all(fs == 0) and np.all(fl == 0) and st.n_contacts == 0 and st.max_overlap == 0
    # bring two spheres into contact: now the kernel runs
    pos2 = pos.copy()
    pos2[1, 0] = pos2[0, 0] + 2 * A
    inter.forces(pos2, vel, np.arange(n), fs, fl)
    assert inter.n_kernel_calls == 1 and inter.pairs.shape[0] == 1 and np.any(fs != 0)


def test_verlet_rebuild_rule(channel, P):
    pos = dilute_lattice()
    n = len(pos)
    inter = Interactions(P, channel)
    agg = np.arange(n)
    inter.update_neighbours(pos, agg)
    assert inter.n_builds == 1
    p = pos.copy()
    p[2, 1] += 0.45 * P.skin
    assert not inter.update_neighbours(p, agg) and inter.n_builds == 1
    p[2, 1] += 0.1 * P.skin
    assert inter.update_neighbours(p, agg) and inter.n_builds == 2
    # periodic wrap is not a displacement
    p2 = p.copy()
    p2[0, 0] += L
    assert not inter.update_neighbours(p2, agg)


def test_verlet_list_gives_same_forces_as_fresh_lists(channel):
    """A random walk of a dense suspension: the persistent (skin) lists give the forces of lists
    rebuilt from scratch at every step."""
    P = lattice_params(lubrication_wall=True)
    rng = np.random.default_rng(2)
    n = 120
    pos = np.column_stack([rng.random(n) * L, A + rng.random(n) * (H - 2 * A), A + rng.random(n) * (H - 2 * A)])
    vel = rng.standard_normal((n, 3)) * UTAU
    agg = np.arange(n) // 2
    inter = Interactions(P, channel)
    f1, l1, f2, l2 = (np.empty((n, 3)) for _ in range(4))
    for step in range(25):
        pos += rng.standard_normal((n, 3)) * 0.05 * P.skin
        st1 = inter.forces(pos, vel, agg, f1, l1)
        st2 = Interactions(P, channel).forces(pos, vel, agg, f2, l2)
        np.testing.assert_allclose(f1, f2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(l1, l2, rtol=1e-12, atol=1e-12)
        assert (st1.n_contacts_ss, st1.n_contacts_sw, st1.n_lub_ss, st1.n_lub_sw) == \
               (st2.n_contacts_ss, st2.n_contacts_sw, st2.n_lub_ss, st2.n_lub_sw)
    assert 1 < inter.n_builds < 25
    assert st1.n_contacts_ss > 0 and st1.n_lub_ss > 0 and st1.n_lub_sw + st1.n_contacts_sw > 0


@pytest.mark.parametrize("gap_over_a", [0.0, -0.004, 0.01])
def test_a_pair_born_at_contact_gets_the_ordinary_spring(channel, P, gap_over_a):
    """The spheres of a failed bond start at gap 0: they meet like any other pair, eq. A4 from the
    first step (k delta0 at s = 0), no special case."""
    s = gap_over_a * A
    n = unit([0.3, -0.5, 0.8])
    r2 = np.array([60.0, 30, 30])
    pos = np.array([r2 + (2 * A + s) * n, r2])
    fs, _, st, _ = evaluate(lattice_params(lubrication=False), channel, pos)
    np.testing.assert_allclose(fs[0], P.k * (P.delta0_ss - s) * n, rtol=1e-10)
    np.testing.assert_allclose(fs[1], -fs[0], rtol=1e-14)
    assert st.n_contacts_ss == 1 and st.max_overlap_ss == pytest.approx(max(0.0, -s) / A, abs=1e-15)


def _broken_tetrahedron():
    """Four single spheres at the corners of a tetrahedron of edge 2a + gap (the four fragments
    of a quadruplet whose six bonds failed), pressed together: each approaches the centroid."""
    c = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=np.float64) / math.sqrt(8.0)
    gap = 0.002 * A
    pos = np.array([60.0, 30.0, 30.0]) + (2 * A + gap) * c
    v = -0.1 * UTAU * c * math.sqrt(8.0 / 3.0)
    return pos, v


def test_gauss_seidel_sweeps_stop_when_converged(channel):
    """Links that share bodies (the four spheres of a broken tetrahedron) need many sweeps to reach
    the coupled backward-Euler solution (M + dt sum zeta n n^T) v = M v* of the implicit step; a
    single sweep leaves the velocities more than ten times the solution's own size away from it,
    some pairs approaching, others flying apart (in a run: the creep into overlap of
    docs/notes/2026-12-24-contacts.md). An isolated link is exact after one sweep, and further
    sweeps leave it bitwise as it is."""
    P = lattice_params(**LUB_ONLY)
    inter = Interactions(P, channel)
    inv_mass, inv_inertia, arm = single_sphere_bodies(4, P)
    pos, v0 = _broken_tetrahedron()
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    K = np.zeros((12, 12))
    for i, j in pairs:
        n = unit(pos[i] - pos[j])
        e = np.zeros((12, 3))
        e[3 * i:3 * i + 3], e[3 * j:3 * j + 3] = np.eye(3), -np.eye(3)
        zeta = P.c_lub * (1.0 / (np.linalg.norm(pos[i] - pos[j]) - 2 * A) - 1.0 / P.s0)
        K += zeta * (e @ np.outer(n, n) @ e.T)
    v_ref = np.linalg.solve(P.m0 * np.eye(12) + K, P.m0 * v0.ravel()).reshape(4, 3)

    v1, v50 = v0.copy(), v0.copy()
    implicit_step(inter, pos, np.arange(4), arm, (v1, np.zeros((4, 3)), inv_mass, inv_inertia), n_sweeps=1)
    implicit_step(inter, pos, np.arange(4), arm, (v50, np.zeros((4, 3)), inv_mass, inv_inertia), n_sweeps=50)
    np.testing.assert_allclose(v50, v_ref, rtol=0, atol=1e-9 * np.abs(v0).max())
    assert np.abs(v1 - v_ref).max() > 10 * np.abs(v_ref).max() > 0
    np.testing.assert_allclose(v50.sum(axis=0), v0.sum(axis=0), atol=1e-15)  # momentum
    # an isolated pair: one sweep or fifty, bitwise the same
    out = []
    for ns in (1, 50):
        v = v0[:2].copy()
        J = implicit_step(inter, pos[:2], np.arange(2), arm[:2], (v, np.zeros((2, 3)), inv_mass[:2], inv_inertia[:2]),
                          n_sweeps=ns, scheme="gap-integral")[1]
        out.append((v, J))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


@pytest.mark.parametrize("which", ["pair", "wall"])
def test_a_list_naming_a_sphere_that_does_not_exist_stops_the_run(P, channel, monkeypatch, which):
    """The kernels read sphere data without bounds checks: a list that names sphere 7845 of 2
    (what a stale numba cache once returned) stops with a message saying what to delete."""
    pos = np.array([[20.0, 30.0, 30.0], [33.0, 30.0, 30.0]])
    if which == "pair":
        monkeypatch.setattr(it, "build_pair_list", lambda *a: np.array([[0, 7845]], dtype=np.int64))
    else:
        monkeypatch.setattr(it, "build_wall_list", lambda *a: np.array([-3], dtype=np.int64))
    inter = Interactions(P, channel)
    with pytest.raises(RuntimeError, match=rf"the {which} list names sphere .* of 2 spheres.*numba cache"):
        inter.build(pos, np.arange(2, dtype=np.int64))
    monkeypatch.undo()
    inter.build(pos, np.arange(2, dtype=np.int64))  # the real lists pass (surfaces a/6 apart: listed)
    assert inter.pairs.tolist() == [[0, 1]]
