"""Contact loads per sphere (eqs 3-4) and per contact point (Appendix) of solver.contacts."""
import numpy as np
import pytest
from numpy.testing import assert_allclose

from solver.particles.contacts import (
    agglomerate_contacts, sphere_contact_loads, splitter,
)
from solver.particles.rigid import Agglomerates, quat_to_matrix, random_orientation, shape

A = 6.0
RHO = 1.1
KINDS3 = ("doublet", "triplet", "quadruplet")
NSPH = {"doublet": 2, "triplet": 3, "quadruplet": 4}


def _bodies(kind, N, rng, omega_scale=0.0):
    return Agglomerates.create(kind, rng.uniform(0, 50, (N, 3)), random_orientation(rng, N), A, RHO,
                               v=rng.normal(size=(N, 3)), omega=omega_scale * rng.normal(size=(N, 3)))


def _net(b, Fc, Tc):
    """Net force and net moment about the centre of mass of per-sphere loads (N, 3)."""
    F = np.zeros((b.n, 3))
    M = np.zeros((b.n, 3))
    np.add.at(F, b.agg, Fc)
    np.add.at(M, b.agg, Tc + np.cross(b.arm, Fc))
    return F, M


def _blocks(b, kind, arr):
    _, idx = b.spheres_of(kind)
    return arr[idx]


# ----------------------------------------------------------------------------------- eqs 3-4
@pytest.mark.parametrize("kind", KINDS3)
def test_eq34_internal_loads_are_in_equilibrium(kind):
    """With Euler accelerations the F_c,i, T_c,i of arbitrary loads and spin sum to zero."""
    rng = np.random.default_rng(20)
    b = _bodies(kind, 7, rng, omega_scale=0.3)
    scale = b.m0 * A
    Fi = rng.normal(size=b.r.shape) * b.m0
    Ti = rng.normal(size=b.r.shape) * scale
    Fc, Tc, _ = agglomerate_contacts(b, Fi, Ti)
    F, M = _net(b, Fc, Tc)
    assert_allclose(F, 0.0, atol=1e-12 * b.m0)
    assert_allclose(M, 0.0, atol=1e-11 * scale)


@pytest.mark.parametrize("kind,axis", [("doublet", [1.0, 0, 0]), ("triplet", [0, 0, 1.0]),
                                       ("quadruplet", [0.3, -0.5, 0.8])])
def test_uniform_rotation_gives_centripetal_force(kind, axis):
    """Spin about a principal axis, no load: F_c,i = -m0 w^2 (lever arm normal to w), T_c,i = 0."""
    rng = np.random.default_rng(21)
    q = random_orientation(rng)
    R = quat_to_matrix(q)
    w = 0.05 * R @ np.asarray(axis)  # body principal axis -> world
    b = Agglomerates.create(kind, [[1.0, 2.0, 3.0]], q, A, RHO, omega=w)
    Z = np.zeros_like(b.r)
    Fc, Tc, per_kind = agglomerate_contacts(b, Z, Z)
    assert_allclose(b.dwdt, 0.0, atol=1e-18)
    wh = w / np.linalg.norm(w)
    perp = b.arm - np.outer(b.arm @ wh, wh)
    assert_allclose(Fc, -b.m0 * (w @ w) * perp, atol=1e-12 * b.m0 * A * (w @ w))
    assert_allclose(Tc, 0.0, atol=1e-12 * b.m0 * A**2 * (w @ w))
    cl = per_kind[kind][1]
    if kind != "quadruplet":  # tension holds the spheres on their circles
        assert np.all(cl.normal > 0.0)  # (a tetrahedron spun off its symmetry axes has a strut)
    if kind == "doublet":  # spin about a transverse axis: F_n = m0 w^2 a
        assert_allclose(cl.normal, b.m0 * (w @ w) * A, rtol=1e-12)
    if kind == "triplet":  # spin about the normal: F_n = m0 w^2 (2a/sqrt3) / sqrt3
        assert_allclose(cl.normal, b.m0 * (w @ w) * 2 * A / 3, rtol=1e-12)


def test_eq34_formula():
    rng = np.random.default_rng(22)
    b = _bodies("triplet", 2, rng, omega_scale=0.2)
    Fi, Ti = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    dv, dw = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
    Fc, Tc = sphere_contact_loads(Fi, Ti, b.arm, b.agg, dv, dw, b.omega, b.m0, b.I0)
    for s in range(6):
        a, d = b.agg[s], b.arm[s]
        acc = dv[a] + np.cross(dw[a], d) + np.cross(b.omega[a], np.cross(b.omega[a], d))
        assert_allclose(Fc[s], b.m0 * acc - Fi[s], rtol=1e-12)
        assert_allclose(Tc[s], b.I0 * dw[a] - Ti[s], rtol=1e-12)


# ----------------------------------------------------------------------------------- split
def test_system_ranks():
    assert [splitter(k, A).rank for k in KINDS3] == [6, 12, 18]
    for k in KINDS3:
        s = splitter(k, A)
        assert s.A.shape == (6 * NSPH[k], {"doublet": 6, "triplet": 12, "quadruplet": 18}[k])
        assert_allclose(s.S @ s.A, np.eye(s.A.shape[1]), atol=1e-13)  # exact for consistent loads


@pytest.mark.parametrize("kind", KINDS3)
def test_split_recombines_random_equilibrium_loads(kind):
    """Random loads with zero net force and moment, random orientations: exact round trip."""
    rng = np.random.default_rng(23)
    N, n = 50, NSPH[kind]
    b = _bodies(kind, N, rng)
    Fc = rng.normal(size=(N * n, 3))
    Tc = rng.normal(size=(N * n, 3)) * A
    F, _ = _net(b, Fc, Tc)
    Fc -= F[b.agg] / n
    _, M = _net(b, Fc, Tc)
    Tc -= M[b.agg] / n
    F, M = _net(b, Fc, Tc)
    assert_allclose(F, 0, atol=1e-13)
    assert_allclose(M, 0, atol=1e-12 * A)
    Fcb, Tcb = _blocks(b, kind, Fc), _blocks(b, kind, Tc)
    sp = splitter(kind, A)
    cl = sp.split(b.q, Fcb, Tcb)
    assert cl.force.shape == (N, len(sp.pairs), 3)
    assert cl.residual.max() < 1e-12
    F2, T2 = sp.recombine(b.q, cl.force, cl.torque)
    assert_allclose(F2, Fcb, atol=1e-10)
    assert_allclose(T2, Tcb, atol=1e-10 * A)
    assert_allclose(cl.normal, np.einsum("aci,aci->ac", cl.force, cl.nhat), rtol=1e-12, atol=1e-14)
    R = quat_to_matrix(b.q)
    if kind == "triplet":  # couples lie in the plane of centres, normal to their bond
        N_world = R[:, :, 2]
        assert_allclose(np.einsum("aci,ai->ac", cl.torque, N_world), 0.0, atol=1e-10 * A)
        assert_allclose(np.einsum("aci,aci->ac", cl.torque, cl.nhat), 0.0, atol=1e-10 * A)
    if kind == "quadruplet":
        assert_allclose(cl.torque, 0.0)


@pytest.mark.parametrize("kind", KINDS3)
def test_split_of_flow_like_loads(kind):
    """Arbitrary sphere loads and spin -> eqs 3-4 -> split -> recombine to F_c,i, T_c,i."""
    rng = np.random.default_rng(24)
    b = _bodies(kind, 20, rng, omega_scale=0.5)
    Fi = rng.normal(size=b.r.shape) * b.m0
    Ti = rng.normal(size=b.r.shape) * b.m0 * A
    Fc, Tc, per_kind = agglomerate_contacts(b, Fi, Ti)
    sel, cl = per_kind[kind]
    scale = b.m0 * A
    assert cl.residual.max() < 1e-12 * scale
    F2, T2 = splitter(kind, A).recombine(b.q[sel], cl.force, cl.torque)
    assert_allclose(F2, _blocks(b, kind, Fc), atol=1e-10 * scale)
    assert_allclose(T2, _blocks(b, kind, Tc), atol=1e-10 * scale * A)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_doublet_uniaxial_pull_is_tensile(seed):
    rng = np.random.default_rng(seed)
    b = Agglomerates.create("doublet", [[5.0, 5, 5]], random_orientation(rng), A, RHO)
    e = (b.r[1] - b.r[0]) / np.linalg.norm(b.r[1] - b.r[0])  # n_01
    P = 2.5
    Fi = np.array([-P * e, P * e])  # sphere 1 pulled away from sphere 0
    Fc, Tc, per_kind = agglomerate_contacts(b, Fi, np.zeros((2, 3)))
    cl = per_kind["doublet"][1]
    assert_allclose(cl.normal, [[P]], rtol=1e-13)  # tensile positive
    assert_allclose(cl.force[0, 0], P * e, atol=1e-13)  # sphere 1 pulls sphere 0 towards it
    assert_allclose(cl.torque, 0.0, atol=1e-12)
    assert_allclose(cl.nhat[0, 0], e, atol=1e-14)
    # and compression gives a negative normal force
    _, _, per_kind = agglomerate_contacts(b, -Fi, np.zeros((2, 3)))
    assert_allclose(per_kind["doublet"][1].normal, [[-P]], rtol=1e-13)


def test_doublet_direct_equals_least_squares_for_consistent_loads():
    rng = np.random.default_rng(25)
    b = _bodies("doublet", 10, rng, omega_scale=0.5)
    Fc, Tc, per_kind = agglomerate_contacts(b, rng.normal(size=(20, 3)), rng.normal(size=(20, 3)))
    sp = splitter("doublet", A)
    cl = per_kind["doublet"][1]
    R = quat_to_matrix(b.q)
    bvec = sp._rhs(R, Fc.reshape(10, 2, 3), Tc.reshape(10, 2, 3))
    u = bvec @ np.linalg.pinv(sp.A).T
    assert_allclose(np.einsum("aij,aj->ai", R, u[:, :3]), cl.force[:, 0], atol=1e-12)
    assert_allclose(np.einsum("aij,aj->ai", R, A * u[:, 3:]), cl.torque[:, 0], atol=1e-11)
    # the couple at the contact point: T_c,0 minus the moment of the force about the centre
    assert_allclose(cl.torque[:, 0], Tc[0::2] - A * np.cross(cl.nhat[:, 0], Fc[0::2]), atol=1e-11)


@pytest.mark.parametrize("kind,expect", [("triplet", 1 / np.sqrt(3)), ("quadruplet", 1 / np.sqrt(6))])
def test_symmetric_radial_pull_equal_tension(kind, expect):
    rng = np.random.default_rng(26)
    N = 5
    b = _bodies(kind, N, rng)
    P = 3.0
    Fi = P * b.arm / np.linalg.norm(b.arm, axis=1, keepdims=True)  # outward, in equilibrium
    Fc, Tc, per_kind = agglomerate_contacts(b, Fi, np.zeros_like(Fi))
    cl = per_kind[kind][1]
    assert_allclose(cl.normal, P * expect, rtol=1e-12)
    tang = cl.force - cl.normal[..., None] * cl.nhat
    assert_allclose(tang, 0.0, atol=1e-12)
    assert_allclose(cl.torque, 0.0, atol=1e-11)
    assert cl.residual.max() < 1e-12


def test_triplet_bending_needs_couples():
    """Out-of-plane loads +Q, -2Q, +Q with the in-plane balancing torques: bending couples."""
    b = Agglomerates.create("triplet", [[0.0, 0, 0]], [1.0, 0, 0, 0], A, RHO)
    d, _ = shape("triplet", A)
    Q = 1.0
    Fi = np.array([[0, 0, Q], [0, 0, Q], [0, 0, -2 * Q]])
    # net moment of Fi about the centre; cancel it with equal torques on the three spheres
    M = np.cross(d, Fi).sum(0)
    Ti = np.tile(-M / 3, (3, 1))
    Fc, Tc, per_kind = agglomerate_contacts(b, Fi, Ti)
    cl = per_kind["triplet"][1]
    assert cl.residual.max() < 1e-12
    assert np.abs(cl.torque).max() > 1e-3  # a moment has to be carried
    assert_allclose(cl.torque[..., 2], 0.0, atol=1e-13)  # in the plane of centres
    F2, T2 = splitter("triplet", A).recombine(b.q, cl.force, cl.torque)
    assert_allclose(F2[0], Fc, atol=1e-12)
    assert_allclose(T2[0], Tc, atol=1e-11)


def test_mixed_state_and_shortcuts():
    rng = np.random.default_rng(27)
    kinds = ["doublet", "sphere", "quadruplet", "triplet", "doublet"]
    b = Agglomerates.create(kinds, rng.uniform(0, 50, (5, 3)), random_orientation(rng, 5), A, RHO,
                            omega=0.2 * rng.normal(size=(5, 3)))
    nsph = b.r.shape[0]
    Fi, Ti = rng.normal(size=(nsph, 3)), rng.normal(size=(nsph, 3))
    Fc, Tc, per_kind = agglomerate_contacts(b, Fi, Ti)
    assert set(per_kind) == {"doublet", "triplet", "quadruplet"}
    sel, cl = per_kind["doublet"]
    assert list(sel) == [0, 4]
    _, idx = b.spheres_of("doublet")
    ref = splitter("doublet", A).split(b.q[sel], Fc[idx], Tc[idx])
    assert_allclose(cl.force, ref.force)
    # the lone sphere feels no contact load: F_c = m0 dv/dt - F = 0
    s = b.first[1]
    assert_allclose(Fc[s], 0.0, atol=1e-12)
    assert_allclose(Tc[s], 0.0, atol=1e-12)
    assert isinstance(splitter("sphere", A).split(b.q[[1]], Fc[[s]][None], Tc[[s]][None]).force,
                      np.ndarray)
