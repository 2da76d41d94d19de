"""Sustained contacts in the coupled solver (issue 29): spheres pressed together or on a wall by a
steady load hold their gap, and the spheres of failed bonds, born at contact, meet the ordinary
soft-sphere law (eq. A4 of the seed) from the first step without driving the flow to the Mach cap.

The load: F* = 20 (the seed's estimate of the largest normal force on a doublet in the wall shear,
F_n* = F / (mu gamma_w a^2)), held along the line of centres (or the wall normal) for the seed's
statistics window of 150 / gamma_w (``slow``; a 10 / gamma_w version runs by default). The bound:
the largest overlap below 0.01 a, the seed's statement for its collisions (Appendix). The spring
(k = 349, delta0 = 0.045 at a = 3 in this channel) carries F = 0.60 at a gap delta0 - F/k =
0.043, so the bound is met when the coupling holds the spring's equilibrium; before issue 29 the
pressed spheres of failed bonds crept into overlap at ~0.003 a per 1 / gamma_w
(docs/notes/2026-12-16-bonds.md), and with the ordinary spring the flow reached Mach 0.44 within 4
steps of the failures (test_failed_tetrahedra_complete_under_the_mach_cap)."""
import time

import numpy as np
import pytest
import xarray as xr

from solver.case import settings as settings_mod
from solver.lbm import diagnostics
from solver.particles import rigid
from solver.run import loop as run_mod

#: the tiny channel of tests/scenes/test_breakage.py (H = 15, L = 30 at a = 3, 100 steps per
#: 1 / gamma_w, single-phase Mach 0.074)
CHANNEL = {"a_over_H": 0.2, "resolution": {"a": 3, "steps_per_shear_time": 100}, "initial_flow": "developed",
           "ibm": {"calibrated": False}, "mach_cap": 0.2, "sampling": {"every": 0.05}, "precision": "float32",
           "seed": 2}
F_STAR = 20.0
BOUND = 0.01  # largest overlap / a


def _pressed(what, t_end, f_star):
    """Run ``what`` ('pair': the two fragments of a doublet whose bond fails in the first step,
    pressed together along their line of centres; 'wall': a single sphere starting at contact
    with the z = 0 wall, pressed on it) for ``t_end`` / gamma_w under ``f_star``. Returns the largest
    overlap / a over every sub-step, the peak Mach number (checked against the cap at every
    sample, as a run does), the gap at the end and the wall time."""
    a = 3.0
    spec = dict(CHANNEL, time={"spinup": 0.0, "stats": t_end})
    if what == "pair":
        spec.update(agglomerate="doublet", phi=0.034, bonds={"tensile": 0.002})
    else:
        spec.update(agglomerate="sphere", phi=0.017)
    run = run_mod.CaseRun(settings_mod.from_case(spec), "unused.nc")
    sp, b, geo = run.susp, run.susp.bodies, run.geometry
    assert b.n == 1
    H, nx = geo.nz, geo.nx
    if what == "pair":  # axis at 45 degrees in the flow-gradient plane, off the centre line
        b.x[0] = [nx / 2, H / 2, H / 2 - 2.0]
        b.q[0] = rigid.quat_from_axis(np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0))
    else:
        b.x[0] = [nx / 2, H / 2, a]
    b.L[:] = 0.0
    b.update_spheres()
    run.initialise()
    F = f_star * run.scene.force_unit
    worst = mach = 0.0
    gap = np.nan
    t0 = time.perf_counter()
    while run.fluid.time < run.n_total:
        if what == "pair":
            if run.fluid.time > 0:
                assert b.n == 2, "the bond failed in the first step"
            if b.n == 2:
                d = b.r[1] - b.r[0]
                d[0] -= nx * np.round(d[0] / nx)
                n = d / np.linalg.norm(d)
                sp.F_ext, sp.T_ext = np.array([F * n, -F * n]), np.zeros((2, 3))
        else:
            sp.F_ext, sp.T_ext = np.array([[0.0, 0.0, -F]]), np.zeros((1, 3))
        run.advance()
        if what == "pair" and b.n == 2:
            d = b.r[1] - b.r[0]
            d[0] -= nx * np.round(d[0] / nx)
            gap = np.linalg.norm(d) - 2 * a
        elif what == "wall":
            gap = float(run.susp.inter.wall_gaps(b.r).min())
        worst = max(worst, sp.max_overlap, -gap / a)
        if run.fluid.time % run.sample_every == 0:
            s = diagnostics.summary(run.fluid)
            run.check(s)  # the Mach cap, as in a run: SimulationError above it
            mach = max(mach, s.mach_max)
    return worst, mach, gap, time.perf_counter() - t0, sp.inter.params


#: (what, F*, whether the spring carries the load at the end). A sphere pressed on the wall by
#: F* = 20 settles at a gap of 0.21 lu = 0.07 a, out of the spring's reach (delta0 = 0.0225):
#: the resolved flow between the sphere, sliding with the flow, and the wall carries the load.
#: F* = 200 presses it into the spring (gap 0.008 lu).
CASES = [("pair", F_STAR, True), ("wall", F_STAR, False), ("wall", 10 * F_STAR, True)]


def _check(what, t_end, f_star, on_spring):
    worst, mach, gap, wall, p = _pressed(what, t_end, f_star)
    delta0 = p.delta0_ss if what == "pair" else p.delta0_sw
    print(f"\n[{what} pressed, F* = {f_star:g}, {t_end:g}/gamma_w] largest overlap {worst:.5f} a, peak Mach "
          f"{mach:.4f}, gap at the end {gap:.5f} (delta0 {delta0:.4f}), {wall:.0f} s")
    assert worst < BOUND
    assert gap > 0.0
    if on_spring:
        assert gap < delta0  # held by its spring, at about delta0 - F/k
    assert mach < CHANNEL["mach_cap"]


@pytest.mark.parametrize("what,f_star,on_spring", CASES)
def test_pressed_contacts_hold_for_10_shear_times(what, f_star, on_spring):
    _check(what, 10.0, f_star, on_spring)


@pytest.mark.slow
@pytest.mark.parametrize("what,f_star,on_spring", CASES)
def test_pressed_contacts_hold_for_150_shear_times(what, f_star, on_spring):
    _check(what, 150.0, f_star, on_spring)


def test_failed_tetrahedra_complete_under_the_mach_cap(tmp_path):
    """The explicit-lag failure of docs/notes/2026-12-16-bonds.md: dense quadruplets (phi = 0.15)
    in the tiny channel with tensile strength 0.3; their failed bonds meet the ordinary spring at
    gap 0 (k delta0 at once). With the start-of-step spring as the coupling's other load this
    stopped at Mach 0.44 (cap 0.2) 4 steps after the first failures; now it completes, over 3
    shear times, near the single-phase Mach number (0.074), with no overlap of 0.01 a."""
    spec = dict(CHANNEL, agglomerate="quadruplet", phi=0.15, bonds={"tensile": 0.3},
                time={"spinup": 0.1, "stats": 3.0})
    out = str(tmp_path / "q.nc")
    assert run_mod.CaseRun(settings_mod.from_case(spec), out).run() == "complete"
    with xr.open_dataset(out) as ds:
        mach, ov = float(ds.mach_max.max()), float(ds.max_overlap_over_a.max())
        failed = int(np.isfinite(ds.bond_failure_t_star.values).sum())
    print(f"\n[failed tetrahedra] {failed} bonds failed, peak Mach {mach:.4f}, largest overlap {ov:.5f} a")
    assert failed >= 6  # at least one tetrahedron broke apart
    assert mach < 0.1 and ov < BOUND
