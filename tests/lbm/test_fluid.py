"""Fluid core: the fused in-place kernel against a plain reference step, the square-duct
solution, force balance, mass conservation, precision, viscosity independence of TRT walls."""
import numpy as np
import pytest

from solver.lbm import collision
from solver.lbm import diagnostics
from solver.lbm import fluid
from solver.lbm import geometry
from solver.lbm import lattice
from solver.case import units
from solver.validation import ridge
from solver.validation.duct import duct_flow

from tests.lbm import reference_lbm


def make(nx, ny, nz, nu=0.2, force=(1e-5, 0, 0), periodic=(True, False, False), ridge=None,
         dtype=np.float64, model="trt", wall_velocity=None):
    geo = geometry.Geometry(nx, ny, nz, periodic, ridge, wall_velocity or {})
    return fluid.Fluid(geo, collision.rates(nu, model), force, dtype)


# -- lattice ------------------------------------------------------------------------------------
def test_lattice_isotropy():
    c, w = lattice.c.astype(float), lattice.w
    assert np.isclose(w.sum(), 1.0)
    assert np.allclose(w @ c, 0.0)
    assert np.allclose(np.einsum("q,qa,qb->ab", w, c, c), np.eye(3) / 3)
    assert np.all(lattice.c[lattice.opposite] == -lattice.c)
    feq = lattice.equilibrium(np.array(1.1), np.array([0.02, -0.01, 0.005]))
    assert np.isclose(feq.sum(), 1.1)
    assert np.allclose(c.T @ feq, 1.1 * np.array([0.02, -0.01, 0.005]))


# -- the kernel against the reference step ------------------------------------------------------
@pytest.mark.parametrize("periodic,ridge", [
    ((True, False, False), None),
    ((True, False, False), geometry.Ridge(3, 4, 8)),
    ((True, False, False), geometry.Ridge(2, 0, 3, symmetric=True)),   # ridge across x = 0
    ((True, True, True), None),
    ((True, True, False), None),
])
def test_kernel_matches_reference(periodic, ridge):
    nx, ny, nz = 11, 7, 9
    fl = make(nx, ny, nz, nu=0.7, force=(2e-4, -1e-4, 5e-5), periodic=periodic, ridge=ridge)
    rng = np.random.default_rng(3)
    solid = fl.geometry.solid[1:-1, 1:-1, 1:-1]
    nodes = fl.fluid_nodes
    f0 = lattice.w[:, None] * (1 + 0.05 * rng.standard_normal((19, nodes.size)))
    fl.set_populations(nodes, f0)
    ref = np.zeros((19, nz, ny, nx))
    ref[:, ~solid] = f0
    field = np.zeros((3, nz, ny, nx))
    field[:, ~solid] = 1e-4 * rng.standard_normal((3, nodes.size))
    F = np.zeros((3,) + fl.shape)
    F[:, 1:-1, 1:-1, 1:-1] = field
    total = field + fl.body_force[:, None, None, None]
    for n in range(5):  # both parities
        use = n % 2 == 0
        fl.step(F.astype(fl.dtype) if use else None)
        force = total if use else np.broadcast_to(fl.body_force[:, None, None, None], total.shape)
        ref = reference_lbm.step(ref, solid, force, fl.rates.s_plus, fl.rates.s_minus, periodic)
        got = fl.populations_at(nodes)
        np.testing.assert_allclose(got, ref[:, ~solid], rtol=0, atol=1e-13)


def _random_runs(fl, rng, nruns):
    """Random forced x-runs (some passing x = nx when x is periodic) as ``Fluid.step`` takes them,
    and the mask of the nodes they cover (flat padded indices)."""
    NZ, NY, NX = fl.shape
    geo = fl.geometry
    nx = geo.nx
    per = geo.periodic[0]
    rows = np.sort(rng.choice((np.arange(1, NZ - 1)[:, None] * NY + np.arange(1, NY - 1)[None, :]).ravel(), nruns))
    x0 = rng.integers(1, nx + 1, nruns)
    ln = rng.integers(1, nx + 1, nruns) if per else np.array([rng.integers(1, nx + 2 - s) for s in x0])
    row_first = np.searchsorted(rows, np.arange(NZ * NY + 1)).astype(np.int64)
    mask = np.zeros(fl.N, dtype=bool)
    for r, s, n in zip(rows, x0, ln):
        mask[r * NX + (s - 1 + np.arange(n)) % nx + 1] = True
    return (row_first, x0.astype(np.int64), ln.astype(np.int64)), mask


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("periodic,ridge", [((True, False, False), geometry.Ridge(3, 4, 8)),
                                            ((False, True, True), None)])
def test_force_read_on_runs_only_matches_dense_field(dtype, periodic, ridge):
    """``Fluid.step(force, runs)`` (force read around the forced x-runs only) and
    ``Fluid.step(compact, runs + (base,))`` (the force on slots, as the IBM passes it, the runs'
    slots in shuffled blocks) give exactly the step with the dense field that is zero off the
    runs, at both parities, rows split by the ridge and runs across the periodic x boundary
    included."""
    rng = np.random.default_rng(7)
    fl = [make(13, 7, 9, nu=0.7, periodic=periodic, ridge=ridge, dtype=dtype) for _ in range(3)]
    nodes = fl[0].fluid_nodes
    f0 = lattice.w[:, None] * (1 + 0.05 * rng.standard_normal((19, nodes.size)))
    for x in fl:
        x.set_populations(nodes, f0)
    for n in range(4):
        runs, mask = _random_runs(fl[0], rng, 20)
        F = np.zeros((3, fl[0].N), dtype=dtype)
        F[:, mask] = 1e-4 * rng.standard_normal((3, int(mask.sum())))
        noise = F.copy()
        NZ, NY, NX = fl[0].shape
        no_runs = np.repeat(np.diff(runs[0]) == 0, NX)
        noise[:, no_runs] = 1.0  # rows without runs are not read
        row_first, x0, ln = runs
        nx = fl[0].geometry.nx
        order = rng.permutation(ln.size)  # the runs' slot blocks in another order
        base = np.zeros(ln.size, dtype=np.int64)
        base[order] = np.cumsum(ln[order]) - ln[order]
        compact = np.full((3, int(ln.sum())), np.nan, dtype=dtype)
        row = np.repeat(np.arange(NZ * NY), np.diff(row_first))
        for t in range(ln.size):
            at = row[t] * NX + (x0[t] - 1 + np.arange(ln[t])) % nx + 1
            compact[:, base[t]:base[t] + ln[t]] = F[:, at]
        fl[0].step(F)
        fl[1].step(noise, runs)
        fl[2].step(compact.ravel(), runs + (base,))
        assert np.array_equal(fl[0].f, fl[1].f)
        assert np.array_equal(fl[0].f, fl[2].f)


# -- square duct ---------------------------------------------------------------------------------
def duct_error(H, nu, model="trt", dtype=np.float64, tol=1e-10):
    """Steady duct flow: relative L2 error against the series (``solver.validation.duct``)."""
    return duct_flow(H, nu, model=model, dtype=dtype, tol=tol)[:4]


def test_duct_velocity_and_rotation_at_any_point():
    """The series at continuous points: the node values of ``duct_profile``, and a rotation rate
    half the vorticity, omega = (0, du/dz / 2, -du/dy / 2), against central differences of the
    same series (step 1e-4 H: truncation ~1e-8 relative)."""
    from solver.validation.analytic import duct_profile, duct_velocity_and_rotation
    H, f0, mu = 24, 3e-5, 0.8
    prof = duct_profile(H, f0, mu)
    rng = np.random.default_rng(4)
    j, k = rng.integers(0, H, 6), rng.integers(0, H, 6)
    v, _ = duct_velocity_and_rotation(np.stack([np.zeros(6), j + 0.5, k + 0.5], 1), H, f0, mu)
    np.testing.assert_allclose(v[:, 0], prof[k, j], rtol=1e-12)
    assert not np.any(v[:, 1:])
    p = np.column_stack([np.zeros(5), rng.uniform(1, H - 1, 5), rng.uniform(1, H - 1, 5)])
    _, w = duct_velocity_and_rotation(p, H, f0, mu)
    h = 1e-4 * H

    def u(dy, dz):
        return duct_velocity_and_rotation(p + [0.0, dy, dz], H, f0, mu)[0][:, 0]
    scale = np.abs(w).max()
    np.testing.assert_allclose(w[:, 1], 0.5 * (u(0, h) - u(0, -h)) / (2 * h), rtol=0, atol=1e-6 * scale)
    np.testing.assert_allclose(w[:, 2], -0.5 * (u(h, 0) - u(-h, 0)) / (2 * h), rtol=0, atol=1e-6 * scale)
    assert not np.any(w[:, 0])


def test_duct_profile_accuracy_and_coefficients():
    err, ux, u_a, f0 = duct_error(24, 0.5)
    assert err < 0.01
    mu, H = 0.5, 24
    # mean and peak against 0.035144 and 0.073671 f0 H^2 / mu (node sampling of the peak: 1%)
    assert abs(ux.mean() / (f0 * H ** 2 / mu) / 0.035144 - 1) < 0.005
    assert abs(ux.max() / (f0 * H ** 2 / mu) / 0.073671 - 1) < 0.01


def test_duct_second_order_convergence():
    errs = [duct_error(H, 0.5, tol=1e-9)[0] for H in (12, 24, 48)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.7), (errs, orders)


def test_duct_error_independent_of_viscosity_trt_not_bgk():
    e_lo = duct_error(24, 0.05)[0]
    e_hi = duct_error(24, 1.6)[0]
    assert e_hi < 2 * e_lo and e_lo < 2 * e_hi, (e_lo, e_hi)
    e_bgk = duct_error(24, 1.6, model="bgk")[0]
    assert e_bgk > 5 * e_hi  # BGK moves the bounce-back wall at large nu


def test_float32_bulk_velocity_matches_float64():
    e64, u64, _, _ = duct_error(24, 1.6, dtype=np.float64, tol=1e-8)
    e32, u32, _, _ = duct_error(24, 1.6, dtype=np.float32, tol=1e-6)
    assert abs(u32.mean() / u64.mean() - 1) < 0.005


# -- channel: force balance, mass ---------------------------------------------------------------
def steady_channel(h_over_H, contraction="one-sided", a=1.2, T=400):
    """The channel at steady state from rest (``solver.validation.ridge``): units, geometry, fluid, wall force."""
    return ridge.steady_channel(h_over_H, contraction, a=a, T=T)[:4]


@pytest.mark.parametrize("h,kind", [(0.0, "one-sided"), (0.2, "one-sided"), (0.3, "one-sided"), (0.2, "symmetric")])
def test_force_balance_at_steady_state(h, kind):
    u, geo, fl, F = steady_channel(h, kind)
    body = u.f0 * geo.fluid_count
    assert abs(F[0] / body - 1) < 0.005
    assert abs(F[1]) < 1e-3 * body and abs(F[2]) < 5e-3 * body
    if h == 0.0:
        tau_w = F[0] / (4 * u.H * u.L)  # mean wall shear stress
        assert abs(4 * u.H * tau_w / (u.H ** 2 * u.f0) - 1) < 0.005


def test_mass_conserved_to_round_off():
    u = units.channel_units(channel=units.Channel(h_over_H=0.3), resolution=units.Resolution(a=0.6, steps_per_shear_time=100))
    geo = geometry.channel(u)
    fl = fluid.Fluid(geo, collision.rates(u.nu), (u.f0, 0, 0), np.float64)
    m0 = diagnostics.summary(fl).mass
    fl.run(10_000)
    assert abs(diagnostics.summary(fl).mass - m0) < 1e-11 * m0


def test_moving_walls_give_linear_couette_profile():
    U, nz = 0.01, 16
    fl = make(4, 3, nz, nu=0.5, force=(0, 0, 0), periodic=(True, True, False),
              wall_velocity={"z-": (-U, 0, 0), "z+": (U, 0, 0)})
    fl.run(3000)
    _, u = fl.velocity_at(fl.fluid_nodes)
    ux = u[0].reshape(nz, 3, 4)[:, 0, 0]
    z = np.arange(nz) + 0.5
    np.testing.assert_allclose(ux, -U + 2 * U * z / nz, atol=1e-8)


def test_deformation_rate_matches_finite_differences():
    u, geo, fl, _ = steady_channel(0.0)
    _, U = fl.fields()
    G = diagnostics.deformation_rate(fl, fl.fluid_nodes).reshape(U.shape[1:])
    dz, dy = np.gradient(U[0], axis=0), np.gradient(U[0], axis=1)
    fd = np.sqrt(dz ** 2 + dy ** 2)
    inner = (slice(2, -2), slice(2, -2), slice(None))
    np.testing.assert_allclose(G[inner], fd[inner], rtol=0.02, atol=1e-3 * fd.max())


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("periodic", [(True, False, False), (False, True, True)])
def test_summary_in_one_pass_matches_the_node_by_node_one(dtype, periodic):
    """diagnostics.summary for the uniform body force (one pass over the rows, no field-sized
    arrays) = the same summary from the moments at every fluid node, at both parities, with a
    ridge; a non-finite population is reported with its node."""
    fl = make(70, 9, 11, nu=0.3, force=(2e-5, -1e-5, 3e-6), periodic=periodic, ridge=geometry.Ridge(3, 30, 37),
              dtype=dtype)
    rng = np.random.default_rng(8)
    fl.f[:] = (0.02 * rng.normal(size=fl.f.size)).astype(dtype)
    nodes = fl.fluid_nodes
    F = np.broadcast_to(fl.body_force[:, None], (3, nodes.size))
    for parity in (0, 1):
        fl.parity, fl._prepared = parity, False
        a, b = diagnostics.summary(fl), diagnostics.summary(fl, F)
        assert a.mass == pytest.approx(b.mass, rel=1e-13)
        assert a.u_bulk == pytest.approx(b.u_bulk, rel=1e-12)
        assert a.u_max == pytest.approx(b.u_max, rel=1e-14) and a.where_max == b.where_max
    k = nodes[nodes.size // 3]
    fl.f[fl.src_off[fl.parity][4] + (k // fl.shape[2]) * 19 * fl.shape[2] + k % fl.shape[2]] = np.nan
    a, b = diagnostics.summary(fl), diagnostics.summary(fl, F)
    assert np.isnan(a.u_max) and np.isnan(a.mass) and a.where_max == b.where_max
