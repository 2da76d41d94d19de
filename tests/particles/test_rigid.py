"""Shapes, inertia (eq. A1), quaternions and the Newton-Euler integrator (eq. 2) of solver.rigid."""
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from solver.particles import rigid
from solver.particles.rigid import (
    BODY_AXIS, KINDS, Agglomerates, accelerations, advance, drift,
    euler_angular_acceleration, inertia_tensor, kick, principal_frame, quat_from_axis, quat_integrate,
    quat_mul, quat_to_matrix, random_orientation, shape, sphere_inertia, sphere_mass,
)

A = 6.0
RHO = 1.3


def _eq_a1(d, m0, I0):
    """Eq. A1 written out component by component."""
    I = np.zeros((3, 3))
    for dx, dy, dz in d:
        I += np.array([
            [I0 + m0 * (dy**2 + dz**2), -m0 * dx * dy, -m0 * dx * dz],
            [-m0 * dx * dy, I0 + m0 * (dx**2 + dz**2), -m0 * dy * dz],
            [-m0 * dx * dz, -m0 * dy * dz, I0 + m0 * (dx**2 + dy**2)],
        ])
    return I


def _state(Ib, q, w_world, m=1.0):
    """Arrays of one agglomerate with principal moments Ib, orientation q, angular velocity w."""
    Ib = np.array(Ib, dtype=np.float64)[None]
    q = np.array(q, dtype=np.float64)[None]
    R = quat_to_matrix(q[0])
    L = (R @ np.diag(Ib[0]) @ R.T @ np.asarray(w_world, dtype=np.float64))[None]
    return dict(x=np.zeros((1, 3)), v=np.zeros((1, 3)), q=q, L=np.ascontiguousarray(L),
                m=np.full(1, m), Ib=Ib)


def _run(s, F, T, dt, nstep, every=0):
    dv, dw, om = np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3))
    E = []
    for n in range(nstep):
        advance(s["x"], s["v"], s["q"], s["L"], s["m"], s["Ib"], F, T, dt, 0.0, dv, dw, om)
        if every and n % every == 0:
            E.append(_energy(s))
    return np.array(E)


def _energy(s):
    R = quat_to_matrix(s["q"][0])
    Lb = R.T @ s["L"][0]
    return 0.5 * np.sum(Lb**2 / s["Ib"][0]) + 0.5 * s["m"][0] * np.sum(s["v"][0] ** 2)


# ----------------------------------------------------------------------------------- shapes
@pytest.mark.parametrize("kind", KINDS)
def test_shape_geometry(kind):
    d, pairs = shape(kind, A)
    assert d.shape == (rigid.NSPHERES[kind], 3)
    assert_allclose(d.mean(axis=0), 0.0, atol=1e-14)
    n = len(d)
    assert len(pairs) == n * (n - 1) // 2  # every pair touches for these four kinds
    for i, j in pairs:
        assert_allclose(np.linalg.norm(d[j] - d[i]), 2 * A, rtol=1e-14)
    if kind == "triplet":
        assert_array_equal(pairs, [[0, 1], [1, 2], [2, 0]])
        assert_allclose(d[:, 2], 0.0)  # plane of centres normal to BODY_AXIS
    if kind == "doublet":
        assert_allclose(np.cross(d[1] - d[0], BODY_AXIS), 0.0)
    if kind == "quadruplet":
        assert_array_equal(pairs, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def test_shape_unknown():
    with pytest.raises(ValueError):
        shape("pentuplet", 1.0)


# ----------------------------------------------------------------------------------- inertia
@pytest.mark.parametrize("kind,moments", [
    ("sphere", (0.4, 0.4, 0.4)),
    ("doublet", (2.8, 2.8, 0.8)),
    ("triplet", (3.2, 3.2, 5.2)),
    ("quadruplet", (5.6, 5.6, 5.6)),
])
def test_inertia_closed_forms_and_eq_a1(kind, moments):
    m0, I0 = sphere_mass(A, RHO), sphere_inertia(A, RHO)
    assert_allclose(m0, RHO * 4 * np.pi / 3 * A**3)
    assert_allclose(I0, 0.4 * m0 * A**2)
    d, _ = shape(kind, A)
    I = inertia_tensor(d, m0, I0)
    assert_allclose(I, _eq_a1(d, m0, I0), rtol=1e-14, atol=1e-12 * m0 * A**2)
    # body frame is principal, with the closed-form moments (units of m0 a^2)
    assert_allclose(I / (m0 * A**2), np.diag(moments), atol=1e-13)
    # world frame: rotate the offsets, the tensor rotates as R I R^T
    R = quat_to_matrix(random_orientation(np.random.default_rng(3)))
    assert_allclose(inertia_tensor(d @ R.T, m0, I0), R @ I @ R.T, atol=1e-12 * m0 * A**2)


@pytest.mark.parametrize("kind", KINDS)
def test_inertia_parallel_axis(kind):
    """Sum of sphere tensors about an arbitrary point = I_com + M (|c|^2 1 - c c^T)."""
    m0, I0 = 1.7, 0.4 * 1.7 * A**2
    d, _ = shape(kind, A)
    P = np.array([0.3, -2.0, 5.0]) * A
    rel = d - P
    about_P = sum(I0 * np.eye(3) + m0 * (r @ r * np.eye(3) - np.outer(r, r)) for r in rel)
    c = -P
    M = len(d) * m0
    assert_allclose(about_P, inertia_tensor(d, m0, I0) + M * (c @ c * np.eye(3) - np.outer(c, c)),
                    rtol=1e-13)


def test_principal_frame():
    rng = np.random.default_rng(0)
    d0 = rng.normal(size=(5, 3))
    d, mom, Rp = principal_frame(d0, 1.0, 0.4)
    assert_allclose(inertia_tensor(d, 1.0, 0.4), np.diag(mom), atol=1e-12)
    assert_allclose(d @ Rp.T, d0 - d0.mean(0), atol=1e-12)
    assert_allclose(np.linalg.det(Rp), 1.0)


# ----------------------------------------------------------------------------------- quaternions
def test_quaternion_algebra():
    rng = np.random.default_rng(1)
    p, q = random_orientation(rng, 50), random_orientation(rng, 50)
    Rp, Rq = quat_to_matrix(p), quat_to_matrix(q)
    assert_allclose(np.einsum("aji,ajk->aik", Rp, Rp), np.broadcast_to(np.eye(3), (50, 3, 3)),
                    atol=1e-14)
    assert_allclose(np.linalg.det(Rp), 1.0)
    assert_allclose(quat_to_matrix(quat_mul(p, q)), Rp @ Rq, atol=1e-14)
    # a quarter turn about z sends x to y
    qz = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert_allclose(quat_to_matrix(qz) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_quat_integrate_exact_for_constant_omega():
    rng = np.random.default_rng(2)
    q0 = random_orientation(rng)
    w = np.array([0.3, -1.1, 0.7])
    t = 2.9
    # one step or 1000 steps of the exponential map: same rotation about the fixed axis w
    q1 = quat_integrate(q0, w, t)
    qn = q0.copy()
    for _ in range(1000):
        qn = quat_integrate(qn, w, t / 1000)
    ang = np.linalg.norm(w) * t
    k = w / np.linalg.norm(w)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rrod = np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K
    assert_allclose(quat_to_matrix(q1), Rrod @ quat_to_matrix(q0), atol=1e-14)
    assert_allclose(quat_to_matrix(qn), quat_to_matrix(q1), atol=1e-12)
    # body-frame form: q exp(wb t/2) with wb = R^T w is the same rotation
    wb = quat_to_matrix(q0).T @ w
    assert_allclose(quat_to_matrix(quat_integrate(q0, wb, t, frame="body")), Rrod @ quat_to_matrix(q0),
                    atol=1e-14)
    assert_allclose(quat_integrate(q0, np.zeros(3), 1.0), q0, atol=1e-15)


def test_random_orientation_uniform():
    R = quat_to_matrix(random_orientation(np.random.default_rng(4), 40000))
    # Haar measure: <R> = 0 and <R_ij^2> = 1/3
    assert_allclose(R.mean(axis=0), 0.0, atol=0.015)
    assert_allclose((R**2).mean(axis=0), 1 / 3, atol=0.01)


@pytest.mark.parametrize("vec", [(0.2, -1.0, 3.0), (0, 0, 1.0), (0, 0, -2.0), (1.0, 0, 0)])
def test_quat_from_axis(vec):
    q = quat_from_axis(np.array(vec))
    vec = np.asarray(vec) / np.linalg.norm(vec)
    assert_allclose(quat_to_matrix(q) @ BODY_AXIS, vec, atol=1e-14)
    qs = quat_from_axis(np.array([vec, -vec]))
    assert_allclose(np.einsum("aij,j->ai", quat_to_matrix(qs), BODY_AXIS), [vec, -vec], atol=1e-14)


# ----------------------------------------------------------------------------------- Euler
def test_euler_acceleration_matches_kernel_and_finite_difference():
    rng = np.random.default_rng(5)
    Ib = np.array([2.5, 5.2, 6.5])
    q = random_orientation(rng)
    w = rng.normal(size=3)
    T = rng.normal(size=3)
    s = _state(Ib, q, w)
    Tarr = T[None].copy()
    F = np.zeros((1, 3))
    dv, dw, om = np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3))
    accelerations(s["q"], s["L"], s["m"], s["Ib"], F, Tarr, dv, dw, om)
    R = quat_to_matrix(q)
    Iw = R @ np.diag(Ib) @ R.T
    assert_allclose(om[0], w, rtol=1e-13)
    assert_allclose(dw[0], euler_angular_acceleration(Iw, w, T), rtol=1e-12)
    # central difference of w(t) = I(t)^-1 L(t) along the integrated motion
    h = 1e-4

    def omega_after(dt):
        st = {k: v.copy() for k, v in s.items()}
        _run(st, F, Tarr, dt, 1)
        Rn = quat_to_matrix(st["q"][0])
        return Rn @ ((Rn.T @ st["L"][0]) / Ib)

    assert_allclose((omega_after(h) - omega_after(-h)) / (2 * h), dw[0], rtol=1e-6)


# ----------------------------------------------------------------------------------- integrator
def test_torque_free_asymmetric_body_conserves_L_and_energy():
    """1e5 steps of a free asymmetric top (moments 2.53 : 5.2 : 6.53, an L-shaped triplet)."""
    _, mom, _ = principal_frame([[0, 0, 0], [2, 0, 0], [0, 2, 0]], 1.0, 0.4)
    rng = np.random.default_rng(6)
    w = np.array([0.3, 1.0, 0.2])  # near the unstable middle axis: tumbling, the hard case
    s = _state(mom, random_orientation(rng), w)
    L0, E0 = s["L"].copy(), _energy(s)
    dt = 0.005  # |w| dt = 5.3e-3; t = 500, about 85 turns
    F = T = np.zeros((1, 3))
    E = _run(s, F, T, dt, 100_000, every=50)
    assert_array_equal(s["L"], L0)  # L is never touched by a free drift: exact
    err = np.abs(E / E0 - 1)
    assert err.max() < 5e-7  # measured 1.8e-7
    # bounded, no drift: the second half is no worse than the first
    assert err[len(err) // 2:].max() < 1.5 * err[: len(err) // 2].max()
    assert_allclose(np.linalg.norm(s["q"]), 1.0, rtol=1e-15)


def test_free_symmetric_top_precession_exact():
    """Doublet with tilted w: its axis precesses about L at |L| / I_perp (analytic)."""
    m0, I0 = sphere_mass(A, RHO), sphere_inertia(A, RHO)
    Ib = np.diag(inertia_tensor(shape("doublet", A)[0], m0, I0))
    q0 = quat_from_axis(np.array([0.3, 0.1, 1.0]))
    s = _state(Ib, q0, [0.02, -0.05, 0.04], m=2 * m0)
    L = s["L"][0].copy()
    dt, nstep = 0.1, 20000
    _run(s, np.zeros((1, 3)), np.zeros((1, 3)), dt, nstep)
    t = dt * nstep
    k = L / np.linalg.norm(L)
    ang = np.linalg.norm(L) / Ib[0] * t
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rk = np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K
    axis0 = quat_to_matrix(q0) @ BODY_AXIS
    assert_allclose(quat_to_matrix(s["q"][0]) @ BODY_AXIS, Rk @ axis0, atol=1e-10)


def test_second_order_convergence_of_orientation():
    _, mom, _ = principal_frame([[0, 0, 0], [2, 0, 0], [0, 2, 0]], 1.0, 0.4)
    q0 = random_orientation(np.random.default_rng(7))
    w = np.array([0.5, 0.9, -0.4])
    Z = np.zeros((1, 3))
    res = {}
    for dt in (0.04, 0.02, 0.0025):
        s = _state(mom, q0, w)
        _run(s, Z, Z, dt, int(round(4.0 / dt)))
        res[dt] = quat_to_matrix(s["q"][0])
    e1 = np.abs(res[0.04] - res[0.0025]).max()
    e2 = np.abs(res[0.02] - res[0.0025]).max()
    assert 3.5 < e1 / e2 < 4.5


def test_constant_force_and_torque_exact():
    rng = np.random.default_rng(8)
    bodies = Agglomerates.create("triplet", rng.uniform(10, 20, (3, 3)), random_orientation(rng, 3),
                                 A, RHO, v=rng.normal(size=(3, 3)), omega=0.01 * rng.normal(size=(3, 3)))
    F = rng.normal(size=(3, 3)) * bodies.m0
    T = rng.normal(size=(3, 3)) * bodies.m0 * A
    x0, v0, L0 = bodies.x.copy(), bodies.v.copy(), bodies.L.copy()
    dt, nstep = 0.37, 200
    for _ in range(nstep):
        bodies.advance(F, T, dt)
    t = dt * nstep
    m = bodies.m[:, None]
    assert_allclose(bodies.v * m, v0 * m + F * t, rtol=1e-12)  # momentum grows by F t
    assert_allclose(bodies.x, x0 + v0 * t + 0.5 * F / m * t**2, rtol=1e-12)
    assert_allclose(bodies.L, L0 + T * t, rtol=1e-12)


def test_sphere_under_constant_torque_spins_up_linearly():
    bodies = Agglomerates.create("sphere", [[1.0, 2.0, 3.0]], [1.0, 0, 0, 0], A, RHO)
    T = np.array([[0.0, 0.3, 0.4]]) * bodies.I0
    F = np.zeros((1, 3))
    dt = 0.05
    for n in range(1, 401):
        bodies.advance(F, T, dt)
        if n % 100 == 0:
            t = n * dt
            assert_allclose(bodies.omega, T / bodies.I0 * t, rtol=1e-12, atol=1e-14)
            assert_allclose(bodies.dwdt, T / bodies.I0, rtol=1e-14, atol=1e-14)
    # rotation angle about the fixed axis T: alpha t^2 / 2
    k = T[0] / np.linalg.norm(T[0])
    ang = 0.5 * np.linalg.norm(T[0] / bodies.I0) * t**2  # 50 rad
    expect = np.concatenate([[np.cos(ang / 2)], np.sin(ang / 2) * k])
    assert_allclose(quat_to_matrix(bodies.q[0]), quat_to_matrix(expect), atol=1e-12)


def test_kick_drift_kick_equals_advance():
    rng = np.random.default_rng(9)
    b1 = Agglomerates.create("doublet", rng.uniform(0, 5, (4, 3)), random_orientation(rng, 4), A, RHO,
                             Lx=30.0, v=rng.normal(size=(4, 3)), omega=0.1 * rng.normal(size=(4, 3)))
    b2 = Agglomerates.create("doublet", b1.x, b1.q, A, RHO, Lx=30.0, v=b1.v, omega=b1.omega)
    F = rng.normal(size=(4, 3)) * b1.m0
    T = rng.normal(size=(4, 3)) * b1.I0
    b1.advance(F, T, 0.3)
    kick(b2.v, b2.L, b2.m, F, T, 0.15)
    drift(b2.x, b2.v, b2.q, b2.L, b2.Ib, 0.3, 30.0)
    kick(b2.v, b2.L, b2.m, F, T, 0.15)
    for k in ("x", "v", "q", "L"):
        assert_allclose(getattr(b1, k), getattr(b2, k), rtol=1e-13, atol=1e-15)


# ----------------------------------------------------------------------------------- spheres
def test_periodic_wrap_and_sphere_kinematics():
    rng = np.random.default_rng(10)
    Lx = 40.0
    kinds = ["sphere", "doublet", "triplet", "quadruplet"]
    b = Agglomerates.create(kinds, [[39.9, 5, 5], [0.05, 6, 6], [20, 7, 7], [-0.5, 8, 8]],
                            random_orientation(rng, 4), A, RHO, Lx=Lx,
                            v=[[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 0], [0, 0, 0]],
                            omega=0.05 * rng.normal(size=(4, 3)))
    assert_allclose(b.x[3, 0], 39.5)
    assert_array_equal(b.first, [0, 1, 3, 6, 10])
    b.advance(np.zeros((4, 3)), np.zeros((4, 3)), 0.2)
    assert np.all((b.x[:, 0] >= 0) & (b.x[:, 0] < Lx))
    assert_allclose(b.x[:2, 0], [0.1, 39.85], rtol=1e-12)
    R = quat_to_matrix(b.q)
    arm = np.einsum("sij,sj->si", R[b.agg], b.body)
    assert_allclose(b.arm, arm, atol=1e-14)
    assert_allclose(b.r, b.x[b.agg] + arm, atol=1e-13)  # not wrapped
    assert_allclose(b.vs, b.v[b.agg] + np.cross(b.omega[b.agg], arm), atol=1e-14)
    assert_allclose(np.einsum("aij,aj->ai", b.inertia_world(), b.omega), b.L, rtol=1e-12)
    # sphere velocity = time derivative of the sphere position (central difference)
    h = 1e-5
    Z = np.zeros((4, 3))
    bp = Agglomerates.create(kinds, b.x, b.q, A, RHO, v=b.v, omega=b.omega)
    bm = Agglomerates.create(kinds, b.x, b.q, A, RHO, v=b.v, omega=b.omega)
    bp.advance(Z, Z, h)
    bm.advance(Z, Z, -h)
    assert_allclose((bp.r - bm.r) / (2 * h), b.vs, rtol=1e-6, atol=1e-9)


def test_assemble_loads_moment_sign():
    b = Agglomerates.create("doublet", [[0, 0, 0.0]], quat_from_axis(np.array([1.0, 0, 0])), A, RHO)
    assert_allclose(b.arm, [[-A, 0, 0], [A, 0, 0]], atol=1e-14)
    Fi = np.array([[0, 0, 0], [0, 1.0, 0]])  # +y at +x arm
    Ti = np.array([[0, 0, 0.5], [0, 0, 0]])
    F, T = b.loads(Fi, Ti)
    assert_allclose(F, [[0, 1, 0]])
    assert_allclose(T, [[0, 0, A + 0.5]], atol=1e-13)  # (r - r_a) x F = +z


def test_assemble_loads_random():
    rng = np.random.default_rng(11)
    b = Agglomerates.create(["triplet", "doublet", "quadruplet"], rng.normal(size=(3, 3)),
                            random_orientation(rng, 3), A, RHO)
    Fi, Ti = rng.normal(size=(9, 3)), rng.normal(size=(9, 3))
    F, T = b.loads(Fi, Ti)
    for a in range(3):
        s = b.agg == a
        assert_allclose(F[a], Fi[s].sum(0), atol=1e-13)
        assert_allclose(T[a], (Ti[s] + np.cross(b.r[s] - b.x[a], Fi[s])).sum(0), atol=1e-12)
