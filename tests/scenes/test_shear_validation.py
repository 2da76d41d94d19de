"""Resolved agglomerates in simple shear (scene couette) against creeping-flow results:
a free sphere and a tetrahedral quadruplet rotate at gamma/2; a touching doublet follows Jeffery's
orbit with Bretherton constant B = 0.592 (half-turn period 7.80/gamma) and carries the normal force
F_n = 19.2 mu gamma a^2 sin(2 phi) (physics sheet section 4c). Fast versions at a = 3; the a = 6
versions are marked slow (``pytest -m slow``).

Tolerances on the half-turn period and the peak |F_n*| come from the resolution study of
docs/validation.md (errors at a = 3, 4, 6, 8: period +4.8, +3.8, +2.6, +2.6%; peak -1.8, -1.0,
+0.3, +0.9%) and do not widen with resolution: a = 3 and 4 within 5% (period) and 5% (peak);
a = 6 and 8 within 3% and 5%. What is left at a = 6 and 8 (+2.6% on the period) is the setup
(walls 6a away, finite Re_p), not the resolution."""
import numpy as np
import pytest
import xarray as xr

from solver import case as case_mod
from solver.particles import rigid
from solver import run as run_mod

B_REF, FN_REF, HALF_PERIOD = 0.592, 19.2, 7.80
#: relative tolerances (half-turn period, peak |F_n*|) by sphere radius, from the resolution study
TOLERANCE = {3: (0.05, 0.05), 4: (0.05, 0.05), 6: (0.03, 0.05), 8: (0.03, 0.05)}


def shear_run(tmp_path, kind, a, T, duration, axis=(1.0, 0.0, 0.0), box=12.0, every=0.05):
    spec = {"scene": "couette", "agglomerate": kind, "resolution": {"a": a, "steps_per_shear_time": T},
            "box_over_a": [box, box, box], "initial_axis": list(axis), "time": {"spinup": 0.0, "stats": duration},
            "sampling": {"every": every}, "precision": "float64"}
    case = case_mod.validate(spec)
    out = str(tmp_path / f"{kind}_a{a}.nc")
    run_mod.CaseRun(case, out).run()
    return xr.open_dataset(out)


def spin_rate(ds, t_min=0.5):
    """omega_y / gamma: rotation about the vorticity axis +y of u = gamma (z - H/2) x (so d phi/dt = -omega_y)."""
    sel = ds.t_star > t_min
    return ds.agglomerate_angular_velocity.sel(vec="y")[sel, 0].values * ds.attrs["steps_per_shear_time"]


@pytest.mark.parametrize("kind", ["sphere", "quadruplet"])
def test_sphere_and_tetrahedron_rotate_at_half_the_shear_rate(tmp_path, kind):
    ds = shear_run(tmp_path, kind, 3, 650, 1.0, axis=(0.3, 0.4, 1.0))
    w = spin_rate(ds)
    print(f"\n[{kind} a=3] omega/(gamma/2) = {2 * w.mean():.4f} (+- {2 * w.std():.1e})")
    assert abs(2 * w.mean() - 1) < 0.02


def doublet_analysis(ds, t_min=0.5):
    q = ds.agglomerate_orientation[:, 0].values
    p = rigid.quat_to_matrix(q) @ rigid.BODY_AXIS
    phi = np.unwrap(np.arctan2(p[:, 2], p[:, 0]))
    t = ds.t_star.values
    sel = t > t_min
    w = spin_rate(ds, t_min)  # = -dphi/dt / gamma
    # least squares for w = (1 - B cos 2 phi) / 2
    c2 = np.cos(2 * phi[sel])
    B = -np.polyfit(c2, 2 * w, 1)[0]
    Fn = ds.Fn_star[:, 0].values[sel]
    s2 = np.sin(2 * phi[sel])
    C = float(np.dot(Fn, s2) / np.dot(s2, s2))
    # half-turn period from the time taken for phi to fall by pi
    k = np.flatnonzero(phi <= phi[sel][0] - np.pi)
    t_half = float(t[k[0]] - t[sel][0]) if k.size else np.nan
    return B, C, t_half, float(np.abs(Fn).max())


def test_doublet_in_shear_a3(tmp_path):
    ds = shear_run(tmp_path, "doublet", 3, 650, 8.8, axis=(1.0, 0.0, 0.0))
    B, C, t_half, peak = doublet_analysis(ds)
    print(f"\n[doublet a=3] B = {B:.4f} (ref {B_REF}); half-turn period {t_half:.3f}/gamma (ref {HALF_PERIOD}); "
          f"F_n* = {C:.2f} sin 2phi (ref {FN_REF}), peak |F_n*| = {peak:.2f}")
    tol_period, tol_peak = TOLERANCE[3]
    assert abs(t_half / HALF_PERIOD - 1) < tol_period
    assert abs(peak / FN_REF - 1) < tol_peak
    assert abs(C / FN_REF - 1) < 0.10  # the sin 2phi fit over the whole run


@pytest.mark.slow
@pytest.mark.parametrize("a,T", [(4, 880), (6, 1320), (8, 1760)])
def test_doublet_in_shear_resolution(tmp_path, a, T):
    ds = shear_run(tmp_path, "doublet", a, T, 8.8, axis=(1.0, 0.0, 0.0), every=0.1)
    B, C, t_half, peak = doublet_analysis(ds)
    print(f"\n[doublet a={a}] B = {B:.4f}; half-turn {t_half:.3f}/gamma (error {100 * (t_half / HALF_PERIOD - 1):+.1f}%); "
          f"F_n* = {C:.2f} sin 2phi; peak {peak:.2f} (error {100 * (peak / FN_REF - 1):+.1f}%)")
    tol_period, tol_peak = TOLERANCE[a]
    assert abs(t_half / HALF_PERIOD - 1) < tol_period
    assert abs(peak / FN_REF - 1) < tol_peak
