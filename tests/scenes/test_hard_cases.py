"""Hard cases of the coupled solver that must stay finite, lose no particle and keep overlaps
small (at a = 3, so that they run in seconds): a dense random suspension, an agglomerate driven into
the corner between the ridge and the wall, a contact across the periodic boundary, a light solid,
and dense quadruplets in the ridge corner with the calibrated lubrication law."""
import numpy as np
import pytest
import xarray as xr

from solver.case import settings as settings_mod
from solver.run import loop as run_mod

BASE = {"resolution": {"a": 3, "steps_per_shear_time": 650}, "precision": "float32",
        "time": {"spinup": 0.0, "stats": 0.15}, "sampling": {"every": 0.05}, "initial_flow": "developed"}


def _run(tmp_path, spec, setup=None, steps=None):
    case = settings_mod.from_case({**BASE, **spec})
    run = run_mod.CaseRun(case, str(tmp_path / "hard.nc"))
    if setup is not None:
        setup(run)
    if steps is not None:
        run.n_total = steps
    run.run()
    return run


def _assert_sane(run, max_overlap=0.01):
    b = run.susp.bodies
    assert np.all(np.isfinite(b.x)) and np.all(np.isfinite(b.v))
    with xr.open_dataset(run.out) as ds:
        assert ds.attrs["status"] == "complete"
        ov = ds.max_overlap_over_a.values
    assert ov.max() < max_overlap, ov.max()
    gaps = run.susp.inter.wall_gaps(b.r)
    assert gaps.min() > -0.01 * b.a
    return ov.max()


def test_dense_random_quadruplets(tmp_path):
    run = _run(tmp_path, {"agglomerate": "quadruplet", "phi": 0.15})
    ov = _assert_sane(run)
    print(f"\n[phi 0.15 quadruplets] {run.susp.bodies.n} agglomerates, collisions {run.susp.collisions}, "
          f"max overlap {ov:.4f} a, sub-steps {run.susp.sub_steps_taken}")


def test_agglomerate_driven_into_ridge_corner(tmp_path):
    def setup(run):
        b = run.susp.bodies
        ridge = run.geometry.ridge
        assert b.n == 1
        # one quadruplet just upstream of the ridge, near the z = 0 wall, moving into the corner
        b.q[0] = [1.0, 0.0, 0.0, 0.0]  # apex up: three spheres low, one of them facing the ridge
        b.x[0] = [ridge.x0 - 3.0 - 3.46 - 0.1, 30.0, 3.0 + 1.22 + 0.1]
        b.v[0] = [0.03, 0.0, -0.015]
        b.L[:] = 0.0
        b.update_spheres()
    run = _run(tmp_path, {"agglomerate": "quadruplet", "phi": 0.0011, "h_over_H": 0.3}, setup, steps=150)
    ov = _assert_sane(run)
    gaps = run.susp.inter.wall_gaps(run.susp.bodies.r[:4])
    print(f"\n[ridge corner] collisions {run.susp.collisions}, max overlap {ov:.4f} a, "
          f"closest gap {gaps.min() / 3:.4f} a")
    assert run.susp.collisions >= 1  # it did reach the walls


def test_contact_across_the_periodic_boundary(tmp_path):
    def setup(run):
        b = run.susp.bodies
        L = float(run.geometry.nx)
        # two doublets along x touching (gap 0.005 a) across x = 0, approaching each other
        b.q[:2] = [0.7071067811865476, 0.0, 0.7071067811865476, 0.0]  # body z axis -> world x
        b.x[0] = [L - 6.0 - 0.0075, 30.0, 30.0]  # sphere centres at L - 3.0075 and 3.0075
        b.x[1] = [6.0 + 0.0075, 30.0, 30.0]
        b.v[0], b.v[1] = [0.01, 0, 0], [-0.01, 0, 0]
        assert b.n == 2
        b.L[:2] = 0.0
        b.update_spheres()
        run.susp.inter.build(b.r, b.agg)
    run = _run(tmp_path, {"agglomerate": "doublet", "phi": 0.00105}, setup, steps=200)
    ov = _assert_sane(run)
    print(f"\n[periodic contact] collisions {run.susp.collisions}, max overlap {ov:.4f} a")
    assert run.susp.collisions >= 1


def test_light_solids_density_ratio_1p5(tmp_path):
    run = _run(tmp_path, {"agglomerate": "quadruplet", "phi": 0.031, "density_ratio": 1.5})
    ov = _assert_sane(run)
    print(f"\n[rho_s/rho = 1.5] collisions {run.susp.collisions}, max overlap {ov:.4f} a")


@pytest.mark.slow  # the calibrated law also runs through the CLI (tests/test_cli_scenes.py) and in tests/particles
def test_calibrated_lubrication_quadruplets_in_ridge_corner(tmp_path):
    """phi = 0.15 quadruplets in the ridge channel (h/H = 0.3) with ``prefactor: calibrated``
    (its negative part, where the immersed boundaries over-resolve, limited in the implicit step),
    four of them packed into the corner between the ridge and the z = 0 wall and driven into it."""
    moved = []

    def setup(run):
        b = run.susp.bodies
        ridge = run.geometry.ridge
        L = float(run.geometry.nx)
        # up to four agglomerates moved just upstream of the ridge, near the z = 0 wall (apex up),
        # moving into the corner; each the one nearest to its target, and only where it fits
        for k in range(4):
            target = np.array([ridge.x0 - 3.0 - 3.46 - 0.1, (k + 0.5) * run.geometry.ny / 4, 3.0 + 1.22 + 0.1])
            m = int(np.argmin(((b.x - target) ** 2).sum(axis=1)))
            old = b.x[m].copy(), b.q[m].copy()
            b.x[m], b.q[m] = target, [1.0, 0.0, 0.0, 0.0]
            b.update_spheres()
            mine = b.agg == m
            d = b.r[mine][:, None, :] - b.r[~mine][None, :, :]
            d[..., 0] -= L * np.round(d[..., 0] / L)
            if np.sqrt((d * d).sum(axis=2)).min() > 2.1 * b.a:
                b.v[m], b.L[m] = [0.03, 0.0, -0.015], 0.0
                moved.append(m)
            else:
                b.x[m], b.q[m] = old
            b.update_spheres()
        run.susp.inter.build(b.r, b.agg)
    spec = {"agglomerate": "quadruplet", "phi": 0.15, "h_over_H": 0.3, "interactions": {"prefactor": "calibrated"}}
    run = _run(tmp_path, spec, setup, steps=300)
    assert run.susp.inter.params.prefactor == "calibrated" and len(moved) >= 2
    ov = _assert_sane(run, max_overlap=0.015)   # the soft-sphere bound, delta0_ss = 0.015 a
    assert np.all(np.isfinite(run.susp.f_lub)) and np.all(np.isfinite(run.susp.bodies.omega))
    print(f"\n[calibrated, ridge corner, phi 0.15] {run.susp.bodies.n} agglomerates, collisions "
          f"{run.susp.collisions}, max overlap {ov:.4f} a, sub-steps {run.susp.sub_steps_taken}")
