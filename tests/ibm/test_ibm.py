"""Immersed boundaries (solver.ibm) and the hydrodynamic-radius calibration (solver.calibration).

Fast tests check every claim at a = 3 on small boxes; the slow ones (pytest -m slow) repeat the
physics at the production resolution a = 6.
"""
import math
import os
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from solver.ibm import calibration as cal
from solver.lbm import collision
from solver.lbm import fluid
from solver.lbm import geometry
from solver.ibm import ibm
from solver.particles import rigid
from solver.ibm.ibm import IBM
from solver.ibm.settings import ForcingSettings
from solver.validation.drag import sc_drag

NU3 = cal.nu_production(3.0)  # 0.807: production viscosity at a = 3
NU6 = cal.nu_production(6.0)  # 1.614: the seed's


def periodic_box(L, nu, g=(0.0, 0.0, 0.0)):
    geo = geometry.Geometry(L, L, L, periodic=(True, True, True))
    return fluid.Fluid(geo, collision.rates(nu), body_force=g)


def node_coords(geo, idx):
    """Continuous coordinates (x, y, z) of flat padded node indices."""
    NZ, NY, NX = geo.shape
    pz, r = np.divmod(idx, NY * NX)
    py, px = np.divmod(r, NX)
    return np.stack([px - 0.5, py - 0.5, pz - 0.5], axis=-1)


# ---------------------------------------------------------------------------------------------
# markers and kernels
# ---------------------------------------------------------------------------------------------
def test_markers_cover_the_shell_evenly():
    for r in (2.7, 5.7, 11.7):
        n = ibm.marker_count(r)
        assert n == round(math.pi / 3 * (12 * r * r + 1))
        assert ibm.marker_volume(r, n) == pytest.approx(1.0, abs=0.01)  # one lattice volume each
        p = ibm.fibonacci_sphere(n) * r
        assert_allclose(np.linalg.norm(p, axis=1), r)
        assert np.linalg.norm(p.mean(axis=0)) < 1e-2 * r
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(n) * 1e9
        nearest = d.min(axis=1)
        spacing = math.sqrt(4 * math.pi * r * r / n)  # ~1 lattice spacing
        assert 0.75 * spacing < nearest.min() and nearest.max() < 1.25 * spacing


@pytest.mark.parametrize("kernel", ibm.KERNELS)
def test_kernel_partition_of_unity_and_first_moment(kernel):
    """sum_p phi(p - x) = 1 and sum_p (p - x) phi(p - x) = 0 for any offset, in 1-D."""
    p = np.arange(-4, 5, dtype=float)
    for x in np.linspace(-0.5, 0.5, 23):
        w = ibm.delta_1d(p - x, kernel)
        assert w.sum() == pytest.approx(1.0, abs=1e-14)
        assert np.dot(p - x, w) == pytest.approx(0.0, abs=1e-14)
        assert np.all(w >= 0.0)
    width = ibm.KERNEL_WIDTH[kernel] / 2
    assert ibm.delta_1d(np.array([width, -width, width + 0.3]), kernel) == pytest.approx(0.0, abs=1e-14)


@pytest.mark.parametrize("kernel", ibm.KERNELS)
def test_stencil_moments_in_3d_with_periodic_wrap(kernel):
    """3-D weights sum to one and have zero first moment, also for points whose stencil wraps
    across the periodic boundaries (x near 0, y near L)."""
    L = 10
    geo = geometry.Geometry(L, L, L, periodic=(True, True, True))
    rng = np.random.default_rng(1)
    X = np.vstack([rng.uniform(2, 8, (20, 3)), [[0.1, 9.9, 5.3], [9.95, 0.2, 0.4], [0.0, 5.0, 10.0]]])
    idx, w = ibm.stencils(X, geo, kernel)
    assert np.all(idx[w > 0] >= 0)
    assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    xs = node_coords(geo, np.where(idx >= 0, idx, 0))
    d = xs - X[:, None, :]
    d -= L * np.round(d / L)  # minimum image
    assert_allclose(np.einsum("ms,msk->mk", w, d), 0.0, atol=1e-13)
    # wrapped nodes lie inside the box
    px = idx[idx >= 0] % geo.shape[2]
    assert px.min() >= 1 and px.max() <= L


def test_interpolation_of_a_linear_field_is_exact():
    geo = geometry.Geometry(12, 10, 14, periodic=(False, False, False))
    n = np.arange(np.prod(geo.shape))
    x = node_coords(geo, n)
    A = np.array([0.3, -1.2, 0.7])
    B = np.array([[0.1, 0.2, -0.3], [0.05, -0.4, 0.2], [-0.25, 0.15, 0.3]])
    field = (A[:, None] + B @ x.T)  # (3, N)
    rng = np.random.default_rng(2)
    X = rng.uniform(3.0, 7.0, (50, 3))
    for kernel in ibm.KERNELS:
        idx, w = ibm.stencils(X, geo, kernel)
        assert_allclose(ibm.interpolate(idx, w, field), A + X @ B.T, atol=1e-12)


def test_spreading_conserves_force_and_torque():
    L = 16
    geo = geometry.Geometry(L, L, L, periodic=(True, True, True))
    N = int(np.prod(geo.shape))
    rng = np.random.default_rng(3)
    X = rng.uniform(4, 12, (40, 3))
    Fm = rng.normal(size=(40, 3))
    dV = 0.9
    c = np.array([7.7, 8.1, 8.6])
    for kernel in ibm.KERNELS:
        idx, w = ibm.stencils(X, geo, kernel)
        f = ibm.spread(idx, w, Fm, dV, N)
        assert_allclose(f.sum(axis=1), dV * Fm.sum(axis=0), atol=1e-13)
        xs = node_coords(geo, np.arange(N)) - c
        assert_allclose(np.cross(xs, f.T).sum(axis=0), dV * np.cross(X - c, Fm).sum(axis=0), atol=1e-12)
        # adjoint: <spread(F), u> = dV <F, interpolate(u)>
        u = rng.normal(size=(3, N))
        assert np.sum(f * u) == pytest.approx(dV * np.sum(Fm * ibm.interpolate(idx, w, u)), rel=1e-12)


def test_wall_and_ridge_nodes_get_no_force():
    """Near a wall the solid nodes carry no weight, the rest is renormalised: total force kept."""
    geo = geometry.Geometry(20, 12, 12, periodic=(True, False, False), ridge=geometry.Ridge(3, 8, 12))
    N = int(np.prod(geo.shape))
    X = np.array([[5.0, 0.3, 6.0], [10.0, 6.0, 3.4], [3.0, 6.0, 11.8], [0.2, 11.6, 0.5]])
    idx, w = ibm.stencils(X, geo)
    assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    solid = geo.solid.ravel()
    assert not solid[idx[w > 0]].any()
    assert np.all(w[idx < 0] == 0.0)
    Fm = np.arange(12, dtype=float).reshape(4, 3) - 4.0
    f = ibm.spread(idx, w, Fm, 1.0, N)
    assert_allclose(f.sum(axis=1), Fm.sum(axis=0), atol=1e-13)
    assert np.all(f[:, solid] == 0.0)


def test_no_spheres_cost_nothing():
    fl = periodic_box(8, 0.5)
    ib = IBM(fl, 2.0)
    F, T = ib.forces(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    assert F.shape == (0, 3) and T.shape == (0, 3)
    assert ib.force is None and ib._field is None
    fl.step(ib.force)
    ib.clear()


def test_agglomerates_far_apart_form_separate_clusters():
    """Two doublets far apart form two clusters, each with the inner cells and the loads of a
    doublet alone (a cluster's forcing reads and writes only its own nodes); brought close
    (sphere surfaces 0.5 apart) they form one cluster."""
    a = 2.5

    def run(xs):
        fl = periodic_box(40, 0.4)
        agg = rigid.Agglomerates.create("doublet", np.array(xs), np.array([1.0, 0.0, 0.0, 0.0]), a, 1.5, Lx=40)
        ib = IBM(fl, a)
        fl.prepare()
        F, T = ib.forces_for(agg)
        ib.clear()
        return ib.n_clusters, ib.n_inner_cells, F

    n1, c1, F1 = run([[10.0, 20.0, 20.0]])
    assert n1 == 1 and c1 > 0
    n2, c2, F2 = run([[10.0, 20.0, 20.0], [30.0, 20.0, 20.0]])  # 20 apart, doublets along z
    assert (n2, c2) == (2, 2 * c1)
    assert_allclose(F2[:2], F1, rtol=0, atol=1e-15 * np.abs(F1).max())
    assert_allclose(F2[2:], F1, rtol=0, atol=1e-15 * np.abs(F1).max())
    assert run([[10.0, 20.0, 20.0], [10.0 + 2 * a + 0.5, 20.0, 20.0]])[0] == 1


def test_total_force_is_the_force_on_the_fluid():
    """``total_force`` is minus the marker part of the loads summed over the spheres (the force
    the markers exert on the fluid), and equals the sum of the node force field to round-off."""
    fl = periodic_box(20, 0.5, g=(2e-5, 0.0, 0.0))
    ib = IBM(fl, 2.5)
    assert np.array_equal(ib.total_force, np.zeros(3))
    c = np.array([[6.3, 7.1, 9.4], [13.2, 12.6, 9.9]])
    zero = np.zeros((2, 3))
    for _ in range(3):
        fl.prepare()
        ib.forces(c, zero, zero)
        tot = ib.total_force
        assert tot.shape == (3,)
        assert np.array_equal(tot, -ib.F_ibm.sum(axis=0))
        field = ib.force.reshape(3, -1).sum(axis=1)
        assert_allclose(tot, field, rtol=1e-10, atol=1e-14)
        assert_allclose(ib.node_force.reshape(3, -1).sum(axis=1), field, rtol=1e-6, atol=1e-14)  # float32 sums
        assert abs(tot[0]) > 0.0
        fl.step(ib.node_force, ib.slot_runs)
        ib.clear()
    ib.forces(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    assert np.array_equal(ib.total_force, np.zeros(3))


def test_settings_are_checked():
    fl = periodic_box(8, 0.5)
    for kw, key in ((dict(kernel="cubic"), "ibm.kernel"), (dict(n_iter=0), "ibm.n_iter"),
                    (dict(n_iter=1.5), "ibm.n_iter"), (dict(retraction=-0.1), "ibm.retraction")):
        with pytest.raises(ibm.IBMError, match=key):
            ForcingSettings(**kw)
    with pytest.raises(ibm.IBMError, match="ibm.retraction"):
        IBM(fl, 2.0, ForcingSettings(retraction=2.0))  # the shell inside the sphere: checked with a_input
    with pytest.raises(ibm.IBMError, match="ibm.inner"):
        IBM(fl, 2.0, inner="solid")


# ---------------------------------------------------------------------------------------------
# the calibration table
# ---------------------------------------------------------------------------------------------
def test_table_interpolation_and_range():
    tab = cal.load_table()
    assert cal.settings_match(cal.default_settings(), tab["settings"])
    radii = sorted({e["a"] for e in tab["entries"]})
    assert {3.0, 4.0, 6.0, 8.0, 12.0} <= set(radii)
    e6 = [e for e in tab["entries"] if e["a"] == 6.0 and abs(e["nu"] - cal.NU_SEED) < 1e-9][0]
    assert cal.input_radius(6.0, cal.NU_SEED) == pytest.approx(6.0 - e6["offset"], abs=1e-12)
    assert cal.input_radius(6.0, cal.NU_SEED) == pytest.approx(e6["a_input"], abs=1e-3)
    for e in tab["entries"]:
        assert e["converged"] and abs(e["a_h"] - e["a"]) < 3e-3
        assert 0.0 < e["offset"] < 0.5  # the diffuse shell looks larger than the marker shell
    # in between: between the neighbours' offsets
    a5 = cal.input_radius(5.0, 1.3)
    o4, o6 = 4.0 - cal.input_radius(4.0, 1.3), 6.0 - cal.input_radius(6.0, 1.3)
    assert min(o4, o6) - 1e-12 <= 5.0 - a5 <= max(o4, o6) + 1e-12
    with pytest.raises(cal.CalibrationError, match="outside the calibrated range"):
        cal.input_radius(2.0, 1.0)
    with pytest.raises(cal.CalibrationError, match="outside the calibrated range"):
        cal.input_radius(6.0, 10.0)
    with pytest.raises(cal.CalibrationError, match="settings"):
        cal.input_radius(6.0, 1.6, dict(kernel="peskin4"))
    with pytest.raises(cal.CalibrationError, match="settings"):
        cal.input_radius(6.0, 1.6, dict(warm_start=False))
    # with warm start n_iter is not part of the calibration
    assert cal.input_radius(6.0, 1.6, dict(n_iter=5)) == cal.input_radius(6.0, 1.6)


def test_sangani_acrivos_series():
    assert cal.drag_coefficient_sc(cal.solid_fraction(6.0, 32.0)) == pytest.approx(2.0215, abs=1e-4)
    assert cal.drag_coefficient_sc(cal.solid_fraction(6.0, 48.0)) == pytest.approx(1.5304, abs=1e-4)
    assert cal.drag_coefficient_sc(0.064) == pytest.approx(2.810, abs=2e-3)
    # the inversion returns the radius the drag was made with
    a, L, mu, U = 4.3, 20.0, 0.7, 1e-3
    F = 6 * np.pi * mu * a * U * cal.drag_coefficient_sc(cal.solid_fraction(a, L))
    assert cal.hydrodynamic_radius(F, U, mu, L) == pytest.approx(a, rel=1e-10)


# ---------------------------------------------------------------------------------------------
# a sphere held fixed in a periodic box (Ladd)
# ---------------------------------------------------------------------------------------------
def ladd_drag_error(a, L, nu, n_iter=cal.CALIBRATION_N_ITER, **kw):
    """Relative error of the drag of a calibrated sphere against the simple-cubic-array value
    (``solver.validation.drag.sc_drag``)."""
    err, r = sc_drag(a, nu=nu, L_over_a=L / a, n_iter=n_iter, **kw)
    assert r.converged and r.L == L
    assert r.F_ibm == pytest.approx(r.F, rel=1e-4)  # -sum F_IBM = rho g L^3 at steady state
    return err, r


@pytest.mark.parametrize("L", [12, 22])  # phi = 0.065 (the calibration box) and 0.011
def test_calibrated_drag_a3(L):
    err, r = ladd_drag_error(3.0, L, NU3, tol=3e-5)
    print(f"a = 3, L = {L}: K error {err:+.4%}, {r.steps} steps")
    assert abs(err) < 0.05  # stated tolerance at a = 3 (measured: a few 0.1%)
    assert abs(err) < 0.01


def test_float32_fluid():
    """The force field follows the fluid dtype; the drag is the same in single precision."""
    r = cal.ladd_run(cal.input_radius(3.0, NU3), 12, NU3, dtype=np.float32, tol=1e-4, max_steps=3000)
    assert r.converged and r.a_h == pytest.approx(3.0, abs=2e-3)


def test_drag_across_the_periodic_corner_and_position_dependence():
    """A sphere straddling the periodic corner x = y = z = 0 has exactly the drag of the same
    sphere inside the box (same offsets to the lattice); moving it relative to the lattice
    changes a_h by a few thousandths."""
    a_in = cal.input_radius(3.0, NU3)
    corner = cal.ladd_run(a_in, 12, NU3, tol=3e-5, centre=(0.2, 11.9, 0.45))
    inside = cal.ladd_run(a_in, 12, NU3, tol=3e-5, centre=(6.2, 5.9, 6.45))
    node = cal.ladd_run(a_in, 12, NU3, tol=3e-5, centre=(6.5, 6.5, 6.5))
    assert corner.a_h == pytest.approx(inside.a_h, abs=1e-9)
    assert node.a_h == pytest.approx(3.0, abs=0.01)


def test_warm_started_steady_state_does_not_depend_on_n_iter():
    r30 = cal.ladd_run(2.72, 12, NU3, forcing=ForcingSettings(n_iter=30), tol=3e-5)
    r6 = cal.ladd_run(2.72, 12, NU3, forcing=ForcingSettings(n_iter=6), tol=3e-5)
    assert r6.a_h == pytest.approx(r30.a_h, abs=2e-3)
    assert r30.max_slip_over_U < 1e-3


# ---------------------------------------------------------------------------------------------
# free spheres: momentum, implicit coupling, density ratio
# ---------------------------------------------------------------------------------------------
def free_step(fl, ib, agg, F_o=None, T_o=None):
    fl.prepare()
    Fh, Th = ib.forces_for(agg, F_o, T_o)
    F, T = agg.loads(Fh, Th)
    if F_o is not None:
        F = F + F_o
    if T_o is not None:
        T = T + T_o
    agg.advance(F, T, 1.0)
    fl.step(ib.force)
    ib.clear()
    return Fh, Th


@pytest.mark.parametrize("kind,inner", [("sphere", "lattice"), ("doublet", "lattice"), ("doublet", "rigid")])
def test_total_momentum_grows_by_the_applied_force(kind, inner):
    """Fluid + solid momentum (minus the inner fluid counted in both) grows by exactly the body
    force on the fluid plus the external force on the agglomerate, every step; with the rigid
    inner fluid its momentum is m_f v."""
    L, nu, a = 16, 0.6, 2.5
    g = np.array([2e-6, -1e-6, 5e-7])
    fl = periodic_box(L, nu, g)
    ib = IBM(fl, a, inner=inner)
    agg = rigid.Agglomerates.create(kind, [[3.1, 7.7, 8.4]], rigid.quat_from_axis([1.0, 1.0, 0.3]), a, 1.5,
                                    Lx=L, v=[2e-3, 1e-3, -1e-3], omega=[1e-4, -2e-4, 3e-4])
    F_o = np.array([[1e-3, 2e-3, -1e-3]])
    T_o = np.array([[0.0, 1e-3, 0.0]])
    nodes = fl.fluid_nodes
    applied = g * nodes.size + F_o[0]
    prev = None
    for n in range(40):
        fl.prepare()
        _, j = fl.moments_at(nodes)
        inner = np.zeros(3) if ib.P_inner is None else ib.P_inner.sum(axis=0)
        total = j.sum(axis=1) + agg.m[0] * agg.v[0] - inner
        if prev is not None and n > 1:
            assert_allclose(total - prev, applied, rtol=0, atol=1e-13)
        prev = total
        free_step(fl, ib, agg, F_o, T_o)
        assert_allclose(agg.v, ib.v_end, rtol=0, atol=1e-15)  # implicit target = integrated velocity
        assert_allclose(agg.L, ib.L_end, rtol=1e-12, atol=1e-15)
    assert np.all(np.isfinite(agg.x))


def test_explicit_coupling_is_unstable_implicit_is_not():
    """Why forces_for is implicit: a sphere spinning down at a = 3, rho_s / rho = 1.5."""
    out = {}
    for implicit in (False, True):
        fl = periodic_box(16, NU3)
        ib = IBM(fl, 2.72)
        agg = rigid.Agglomerates.create("sphere", [[8.2, 8.3, 8.1]], (1, 0, 0, 0), 3.0, 1.5, omega=[0, 1e-3, 0])
        w = []
        for _ in range(40):
            fl.prepare()
            Fh, Th = ib.forces_for(agg, implicit=implicit)
            agg.advance(*agg.loads(Fh, Th), 1.0)
            fl.step(ib.force)
            ib.clear()
            w.append(agg.omega[0, 1] / 1e-3)
        out[implicit] = np.abs(w)
    assert not (out[False][-1] < 10.0)  # grows without bound (or overflows)
    assert out[True][-1] < 1e-2 and np.all(out[True][5:] < 0.1)


def settle(a, L, nu, rho_s, steps, Ue=1e-3, n_iter=ibm.N_ITER_DEFAULT, inner="lattice"):
    """A free sphere pulled by a constant force in a periodic box whose fluid carries the opposite
    force (zero total momentum). Returns the histories of v_x and of the relative velocity
    v_x - <u_x> (in units of the velocity a fixed sphere of radius a would have)."""
    K = cal.drag_coefficient_sc(cal.solid_fraction(a, L))
    Fe = 6 * np.pi * nu * a * K * Ue
    gf = -Fe / L ** 3
    fl = periodic_box(L, nu, (gf, 0.0, 0.0))
    ib = IBM(fl, cal.input_radius(a, nu), ForcingSettings(n_iter=n_iter), inner=inner)
    agg = rigid.Agglomerates.create("sphere", [[L / 2 + 0.23, L / 2 + 0.37, L / 2 + 0.1]], (1, 0, 0, 0), a,
                                    rho_s, Lx=L)
    F_o = np.array([[Fe, 0.0, 0.0]])
    nodes = fl.fluid_nodes
    v, rel = [], []
    for n in range(steps):
        fl.prepare()
        Fh, Th = ib.forces_for(agg, F_o, None)
        if n % 10 == 0 or n == steps - 1:
            rho, j = fl.moments_at(nodes)
            Um = np.mean((j[0] + 0.5 * (ib.force[0].reshape(-1)[nodes] + gf)) / rho)
            rel.append((agg.v[0, 0] - Um) / Ue)
        F, T = agg.loads(Fh, Th)
        agg.advance(F + F_o, T, 1.0)
        fl.step(ib.force)
        ib.clear()
        v.append(agg.v[0, 0] / Ue)
    return np.array(v), np.array(rel)


@pytest.mark.parametrize("inner,rho_s", [("lattice", 1.5), ("rigid", 1.5), ("rigid", 2.5)])
def test_density_ratio_1p5_settling_is_stable_and_has_the_calibrated_drag(inner, rho_s):
    """At steady settling the inner fluid moves with the sphere whatever its treatment: the
    rigid one is stable at rho_s / rho_f = 1.5 and 2.5 and gives the calibrated drag too."""
    v, rel = settle(3.0, 12, NU3, rho_s, 300, inner=inner)
    assert np.all(np.isfinite(v))
    assert np.max(np.abs(np.diff(v[100:]))) < 1e-3  # no oscillation once settled
    # terminal drag of the free sphere = drag of the held sphere of the calibration
    assert rel[-1] == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("inner", ["lattice", "rigid"])
def test_density_ratio_1p5_spin_and_translation_decay(inner):
    """Spin and translation decay without overshoot; the translation to the share of the
    momentum that the model conserves: m v0 / (m + fluid outside) with the lattice inner fluid,
    (m - m_f) v0 / (m - m_f + all fluid) with the rigid one (its inner fluid starts at rest, the
    model counts it as moving with the sphere)."""
    for w0, v0 in (([0, 1e-3, 0], [0, 0, 0]), ([0, 0, 0], [1e-3, 0, 0])):
        fl = periodic_box(16, NU3)
        ib = IBM(fl, 2.72, inner=inner)
        agg = rigid.Agglomerates.create("sphere", [[8.2, 8.3, 8.1]], (1, 0, 0, 0), 3.0, 1.5, v=v0, omega=w0)
        hist = []
        for _ in range(80):
            free_step(fl, ib, agg)
            hist.append(np.abs(np.r_[agg.v[0], agg.omega[0]]).max() / 1e-3)
        hist = np.array(hist)
        assert np.all(np.isfinite(hist)) and hist.max() < 1.0
        # rotation decays to zero; translation to the momentum-sharing value m v0 / (m + m_fluid)
        m = agg.m[0]
        mf = 4 * np.pi / 3 * 2.72 ** 3
        share = m / (m + 16 ** 3 - 4 * np.pi / 3 * 27) if inner == "lattice" else (m - mf) / (m - mf + 16 ** 3)
        final = 0.0 if w0[1] else share
        assert hist[-1] == pytest.approx(final, abs=0.01)
        if inner == "rigid":
            assert ib.n_inner_cells == 0  # no inner cells, no level set


def test_the_rigid_inner_fluid_needs_a_body_heavier_than_its_inner_fluid():
    fl = periodic_box(12, NU3)
    ib = IBM(fl, 2.72, inner="rigid")
    agg = rigid.Agglomerates.create("doublet", [[6.1, 6.2, 6.3]], (1, 0, 0, 0), 3.0, 0.5)
    fl.prepare()
    with pytest.raises(ibm.IBMError, match="rigid.*heavier"):
        ib.forces_for(agg)


# ---------------------------------------------------------------------------------------------
# a free sphere in simple shear
# ---------------------------------------------------------------------------------------------
def couette_rotation(a, box, nu, rho_s, steps, gamma=None, n_iter=ibm.N_ITER_DEFAULT):
    """Free sphere at the centre of a Couette cell (walls z = 0, z = H at -U, +U), fluid started
    as the linear profile. Returns omega_y / (gamma / 2) over time."""
    gamma = 2e-4 * 30 / box if gamma is None else gamma
    U = gamma * box / 2
    geo = geometry.Geometry(box, box, box, periodic=(True, True, False),
                            wall_velocity={"z-": (-U, 0.0, 0.0), "z+": (U, 0.0, 0.0)})
    fl = fluid.Fluid(geo, collision.rates(nu))
    nodes = fl.fluid_nodes
    NZ, NY, NX = fl.shape
    z = nodes // (NY * NX) - 0.5
    u0 = np.zeros((3, nodes.size))
    u0[0] = gamma * (z - box / 2)
    fl.initialise(np.ones(nodes.size), u0)
    ib = IBM(fl, cal.input_radius(a, nu), ForcingSettings(n_iter=n_iter))
    agg = rigid.Agglomerates.create("sphere", [[box / 2 + 0.23, box / 2 + 0.37, box / 2]], (1, 0, 0, 0), a,
                                    rho_s, Lx=box)
    w = []
    for _ in range(steps):
        free_step(fl, ib, agg)
        w.append(agg.omega[0, 1] / (gamma / 2))
    return np.array(w), agg


def test_sphere_in_shear_rotates_at_half_the_shear_rate_a3():
    w, agg = couette_rotation(3.0, 30, NU3, 2.5, 500)
    print(f"a = 3: omega / (gamma/2) = {w[-1]:.5f}")
    assert abs(w[-1] - 1.0) < 0.02  # stated tolerance at a = 3 (measured 0.1%)
    assert abs(w[-1] - w[-50]) < 1e-3  # steady
    assert np.abs(agg.omega[0, [0, 2]]).max() < 1e-3 * abs(agg.omega[0, 1])


# ---------------------------------------------------------------------------------------------
# full size (pytest -m slow)
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("L", [24, 45])  # phi = 0.065 and 0.0099
def test_calibrated_drag_a6(L):
    err, r = ladd_drag_error(6.0, L, NU6, tol=1e-5)
    print(f"a = 6, L = {L}: K error {err:+.4%}, {r.steps} steps")
    assert abs(err) < 0.02


@pytest.mark.slow
def test_sphere_in_shear_rotates_at_half_the_shear_rate_a6():
    w, agg = couette_rotation(6.0, 60, NU6, 2.5, 1500)
    print(f"a = 6: omega / (gamma/2) = {w[-1]:.5f}")
    assert abs(w[-1] - 1.0) < 0.02
    assert abs(w[-1] - w[-100]) < 1e-3


@pytest.mark.slow
def test_density_ratio_1p5_settling_a6():
    v, rel = settle(6.0, 24, NU6, 1.5, 800)
    assert np.all(np.isfinite(v))
    assert np.max(np.abs(np.diff(v[300:]))) < 1e-3
    assert rel[-1] == pytest.approx(1.0, abs=0.01)


# ---------------------------------------------------------------------------------------------
# regression against golden outputs (of the implementation before the x-run rewrite)
# ---------------------------------------------------------------------------------------------
def _scene_fluids(periodic, ridge, n=2, nx=26, fluid_cls=fluid.Fluid):
    geo = geometry.Geometry(nx, 15, 16, periodic=periodic, ridge=ridge)
    out = []
    for _ in range(n):
        fl = fluid_cls(geo, collision.rates(0.4), (1e-5, 2e-6, -1e-6))
        nodes = fl.fluid_nodes
        u = 0.01 * np.random.default_rng(5).normal(size=(3, nodes.size))
        fl.initialise(1.0 + 0.01 * np.random.default_rng(6).normal(size=nodes.size), u)
        out.append(fl)
    return out


def _scene_bodies(a, stretch=1.0):
    """Touching spheres (a quadruplet, a triplet), a doublet across x = 0, a sphere close to the
    quadruplet, spheres near the walls: stencils wrap, hit walls and reach other spheres' cells.
    ``stretch`` spreads them along x (a longer box)."""
    kinds = ["quadruplet", "doublet", "sphere", "triplet"]
    x = np.array([[8.0, 7.3, 6.1], [0.7, 7.6, 10.9], [14.6, 8.1, 8.2], [20.0, 9.0, 9.0]])
    x[:, 0] *= stretch
    q = rigid.random_orientation(np.random.default_rng(3), 4)
    rng = np.random.default_rng(4)
    return rigid.Agglomerates.create(kinds, x, q, a, 1.5, Lx=26 * stretch, v=rng.normal(size=(4, 3)) * 1e-3,
                                     omega=rng.normal(size=(4, 3)) * 1e-4)


#: the configurations of the golden outputs: walls, ridge, periodic wrap, touching spheres of one
#: and of different agglomerates, both kernels, implicit and prescribed motion, with and without
#: warm start and the final slip measurement
GOLDEN_CASES = [
    dict(),
    dict(kernel="peskin4"),
    dict(inner="none", implicit=False),
    dict(implicit=False),
    dict(periodic=(True, True, True), warm_start=False, n_iter=2),
    dict(ridge=(3, 5, 12), measure_slip=True),
    dict(periodic=(False, False, False), a=3.3),
]
GOLDEN_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "ibm_golden.npz")
GOLDEN_STEPS = 3
_GOLDEN_NAMES = ("F", "T", "force", "Fm", "slip", "F_ibm", "T_ibm", "P_inner", "v_end", "omega_end")
_DIGEST_SAMPLES = 128
_DIGEST_PROJECTIONS = 8


def golden_run(kw, ibm_cls=IBM, fluid_cls=fluid.Fluid, steps=GOLDEN_STEPS):
    """The outputs of ``steps`` coupled steps of one golden configuration: a dict
    ``"<step>/<name>"`` -> array (loads, node force field, marker forces and slips, inner momenta,
    end-of-step velocities) and ``"f"`` -> the populations at the end. ``ibm_cls``, ``fluid_cls``:
    the immersed boundaries and the fluid (the device pair in tests/cuda/test_device_ibm.py)."""
    kw = dict(kw)
    periodic = kw.pop("periodic", (True, False, False))
    ridge = kw.pop("ridge", None)
    implicit = kw.pop("implicit", True)
    a = kw.pop("a", 2.5)
    (fl,) = _scene_fluids(periodic, None if ridge is None else geometry.Ridge(*ridge), n=1, fluid_cls=fluid_cls)
    agg = _scene_bodies(a)
    forcing = ForcingSettings(**{k: kw.pop(k) for k in ("kernel", "n_iter", "retraction", "warm_start") if k in kw})
    ib = ibm_cls(fl, a, forcing, **kw)
    F_o = np.full((4, 3), 1e-4)
    out = {}
    for s in range(steps):
        fl.prepare()
        if implicit:
            F, T = ib.forces_for(agg, F_o, None)
        else:
            F, T = ib.forces(agg.r, agg.vs, agg.omega[agg.agg])
        vals = [F, T, ib.force, ib.Fm, ib.slip, ib.F_ibm, ib.T_ibm,
                ib.P_inner if ib.inner == "lattice" else np.zeros(1),
                ib.v_end if implicit else np.zeros(1), ib.omega_end if implicit else np.zeros(1)]
        for name, v in zip(_GOLDEN_NAMES, vals):
            out[f"{s}/{name}"] = np.array(v, dtype=np.float64)
        if implicit:
            F, T = agg.loads(F, T)
            agg.advance(F + F_o, T, 1.0)
        fl.step(ib.node_force, ib.slot_runs)  # as Suspension.step: the node force read along its runs
        ib.clear()
    out["f"] = np.array(fl.host_populations(), dtype=np.float64)
    return out


def _projections(x):
    """Projections of the flattened ``x`` on fixed random directions (a fingerprint of all of it)."""
    W = np.random.default_rng(x.size).standard_normal((_DIGEST_PROJECTIONS, x.size))
    return W @ x


def _digest(key, x, rng):
    """Compact record of ``x``: small arrays in full; large ones as values at random nonzero
    entries, projections on random directions and the norms that scale the tolerances."""
    x = x.ravel()
    if x.size <= 64:
        return {key: x}
    nz = np.flatnonzero(x)
    idx = np.sort(rng.choice(nz, size=min(_DIGEST_SAMPLES, nz.size), replace=False)).astype(np.int32)
    return {f"{key}:idx": idx, f"{key}:val": x[idx], f"{key}:proj": _projections(x),
            f"{key}:norm": np.array([np.abs(x).max(initial=0.0), np.linalg.norm(x), x.size])}


def write_golden(ibm_cls=IBM, path=GOLDEN_FILE):
    """Write the golden outputs of every configuration of ``GOLDEN_CASES`` (run with ``ibm_cls``).
    The shipped file was written with the implementation before the x-run rewrite (solver/ibm.py
    of commit 16d084d); rewrite it only for a deliberate change of the results:
    ``python tests/ibm/test_ibm.py --write-golden``."""
    rng = np.random.default_rng(2026)
    rec = {}
    for c, kw in enumerate(GOLDEN_CASES):
        for k, v in golden_run(kw, ibm_cls).items():
            rec.update(_digest(f"{c}/{k}", v, rng))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez_compressed(path, **rec)


@pytest.mark.parametrize("case", range(len(GOLDEN_CASES)))
def test_matches_the_golden_outputs(case):
    """Forces, loads, inner momenta, slips, end-of-step velocities and the fluid of a few coupled
    steps agree to 1e-10 relative with the outputs of the implementation before the x-run
    rewrite (``GOLDEN_FILE``, written by ``write_golden``)."""
    ref = np.load(GOLDEN_FILE)
    got = golden_run(GOLDEN_CASES[case])
    for k, v in got.items():
        key = f"{case}/{k}"
        v = v.ravel()
        if key in ref:
            y = ref[key]
            assert v.shape == y.shape, key
            assert_allclose(v, y, rtol=0, atol=1e-10 * (np.abs(y).max() + 1e-30), err_msg=key)
            continue
        vmax, vnorm, n = ref[f"{key}:norm"]
        assert v.size == int(n), key
        assert_allclose(v[ref[f"{key}:idx"]], ref[f"{key}:val"], rtol=0, atol=1e-10 * vmax + 1e-300, err_msg=key)
        assert_allclose(_projections(v), ref[f"{key}:proj"], rtol=0, atol=1e-10 * vnorm + 1e-300, err_msg=key)
        assert np.abs(v).max(initial=0.0) == pytest.approx(vmax, rel=1e-10, abs=1e-300), key


def _two_coupled_steps(nthr, scene=None, share=IBM.SPLIT_SHARE):
    """Two implicit coupled steps of the golden scene stretched along x on ``nthr`` threads, the
    parallel path forced, clusters above ``share`` (``IBM.SPLIT_SHARE``) forced by all threads
    together: per step (F, T, node force, inner momenta, marker forces), and the number of
    clusters. ``scene``: (periodic, a, stretch, nx) of the fluid and the spheres (default: x
    periodic, a = 2.5, stretched 3 times along x, nx = 78)."""
    import numba

    periodic, a, stretch, nx = scene or ((True, False, False), 2.5, 3.0, 78)
    old = numba.get_num_threads()
    numba.set_num_threads(nthr)
    try:
        (fl,) = _scene_fluids(periodic, None, n=1, nx=nx)
        agg = _scene_bodies(a, stretch=stretch)
        ib = IBM(fl, a)
        ib.SERIAL_MARKERS = 0  # run the parallel path even on this small case
        ib.SPLIT_SHARE = share
        out = []
        for _ in range(2):
            fl.prepare()
            F, T = ib.forces_for(agg)
            out.append((F, T, ib.force.copy(), ib.P_inner.copy(), ib.Fm.copy()))
            agg.advance(*agg.loads(F, T), 1.0)
            fl.step(ib.force)
            ib.clear()
    finally:
        numba.set_num_threads(old)
    return out, ib.n_clusters


def _bitwise_equal(a, b):
    return all(np.array_equal(x, y) for sa, sb in zip(a, b) for x, y in zip(sa, sb))


def _two_coupled_steps_at(nthr, scene, share, tmp_path):
    """:func:`_two_coupled_steps` at ``nthr`` threads: in this process where numba has that many,
    else in a child process started with ``NUMBA_NUM_THREADS=nthr`` (the kernels come from the
    on-disk cache)."""
    import numba
    import subprocess

    if nthr <= numba.config.NUMBA_NUM_THREADS:
        return _two_coupled_steps(nthr, scene, share)[0]
    out = tmp_path / f"steps{nthr}.npz"
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, NUMBA_NUM_THREADS=str(nthr),
               PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
    subprocess.run([sys.executable, os.path.abspath(__file__), "--two-steps", str(nthr), str(out), repr(scene),
                    repr(share)], check=True, env=env)
    rec = np.load(out)
    return [tuple(rec[f"{s}/{k}"] for k in range(5)) for s in range(2)]


@pytest.mark.parametrize("scene", [None, ((True, True, True), 3.0, 3.0, 78), ((True, False, False), 2.5, 1.0, 26)])
def test_result_does_not_depend_on_the_thread_count(scene, tmp_path):
    """Bitwise the same results at 1 thread (every cluster on one worker), at 2 and 3 threads
    (3 in a child process where numba has fewer) with the default share-out, and at 2 and 3
    threads with every cluster forced by all workers together (``SPLIT_SHARE`` 0: z-slabs per
    worker, owner-computes spreading): also with z periodic (the slabs wrap) and with the
    spheres' reach joining most of them into one cluster (a = 3), and with the markers of one
    agglomerate reaching another's inner cells (the golden scene unstretched)."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one numba thread only (NUMBA_NUM_THREADS)")
    one, ncl = _two_coupled_steps(1, scene)
    assert ncl >= 1 and np.abs(one[-1][2]).max() > 0
    for n in (2, 3):
        for share in (IBM.SPLIT_SHARE, 0.0):
            assert _bitwise_equal(one, _two_coupled_steps_at(n, scene, share, tmp_path)), (n, share)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("periodic", [(True, False, False), (False, True, True)])
def test_moments_on_runs_match_moments_at(dtype, periodic):
    """Fluid.moments_on_runs (x-runs, also across the periodic x boundary) = Fluid.moments_at."""
    geo = geometry.Geometry(20, 9, 7, periodic=periodic)
    fl = fluid.Fluid(geo, collision.rates(0.3), body_force=(1e-5, 0, 0), dtype=dtype)
    rng = np.random.default_rng(0)
    fl.f[:] = 0.01 * rng.normal(size=fl.f.size)
    _, NY, NX = fl.shape
    for parity in (0, 1):
        fl.parity, fl._prepared = parity, False
        rows, x0, ln, nodes = [], [], [], []
        for z in range(1, 8):
            for y in range(1, 10):
                s = int(rng.integers(1, 21))
                L = int(rng.integers(1, 21 if periodic[0] else 22 - s))
                rows.append(z * NY + y)
                x0.append(s)
                ln.append(L)
                nodes += [z * NY * NX + y * NX + (s + i - 1) % 20 + 1 for i in range(L)]
        rows, x0, ln = (np.array(v, dtype=np.int64) for v in (rows, x0, ln))
        base = np.concatenate([[0], np.cumsum(ln)[:-1]]).astype(np.int64)
        out = np.zeros((ln.sum(), 4))
        fl.moments_on_runs(rows, x0, ln, base, out)
        rho, j = fl.moments_at(np.array(nodes, dtype=np.int64))
        assert_allclose(out[:, 3], rho, rtol=0, atol=1e-13)
        assert_allclose(out[:, :3], j.T, rtol=0, atol=1e-13)


def accuracy_against_n_iter(n_iters=(1, 2, 3), a=3.0):
    """The quick physics checks of this file for each number of forcing passes: the drag of a
    sphere held in a periodic box against the simple-cubic array (Sangani & Acrivos), the
    terminal drag of a free settling sphere (rho_s / rho = 1.5) against the held one, the rotation
    rate of a free sphere in simple shear (creeping flow: gamma / 2) and its spurious spin about
    the other axes. Prints one line per n_iter."""
    nu = cal.nu_production(a)
    L, box = int(4 * a), int(10 * a)
    steps_settle, steps_shear = int(100 * a), int(500 * a / 3)
    print(f"a = {a}, nu = {nu:.4f}: held sphere L = {L}; settling L = {L}, {steps_settle} steps; "
          f"shear box {box}, {steps_shear} steps")
    for n in n_iters:
        err, r = ladd_drag_error(a, L, nu, tol=3e-5 if a < 5 else 1e-5, n_iter=n)
        _, rel = settle(a, L, nu, 1.5, steps_settle, n_iter=n)
        w, agg = couette_rotation(a, box, nu, 2.5, steps_shear, n_iter=n)
        spin = np.abs(agg.omega[0, [0, 2]]).max() / abs(agg.omega[0, 1])
        print(f"n_iter {n}: held drag K/K_SC - 1 = {err:+.4%} ({r.steps} steps, slip/U {r.max_slip_over_U:.1e}); "
              f"free settling drag / held - 1 = {rel[-1] - 1.0:+.4%}; shear omega / (gamma/2) - 1 = "
              f"{w[-1] - 1.0:+.4%} (change over the last 10%: {w[-1] - w[-max(2, steps_shear // 10)]:+.1e}), "
              f"spurious spin {spin:.1e}", flush=True)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--two-steps"]:
        # python tests/ibm/test_ibm.py --two-steps NTHR OUT.npz SCENE SHARE (for the thread-count test)
        import ast

        steps, _ = _two_coupled_steps(int(sys.argv[2]), ast.literal_eval(sys.argv[4]), float(sys.argv[5]))
        np.savez(sys.argv[3], **{f"{s}/{k}": v for s, st in enumerate(steps) for k, v in enumerate(st)})
    elif sys.argv[1:] == ["--write-golden"]:
        write_golden()
        print(f"wrote {GOLDEN_FILE}")
    elif sys.argv[1:2] == ["--accuracy"]:
        # python tests/ibm/test_ibm.py --accuracy [a] [n_iter ...]
        rest = [float(v) for v in sys.argv[2:]]
        accuracy_against_n_iter(tuple(int(v) for v in rest[1:]) or (1, 2, 3), rest[0] if rest else 3.0)
    else:
        raise SystemExit("usage: python tests/ibm/test_ibm.py --write-golden | --accuracy [a] [n_iter ...] | "
                         "--two-steps NTHR OUT.npz SCENE SHARE")
