"""Resolved agglomerates in simple shear (scene couette) against creeping-flow results:
a free sphere and a tetrahedral quadruplet rotate at gamma/2; a touching doublet follows Jeffery's
orbit with Bretherton constant B = 0.592 (half-turn period 7.80/gamma) and carries the normal force
F_n = 19.2 mu gamma a^2 sin(2 phi) (physics sheet section 4c). Fast versions at a = 3 (the doublet
at the default profile's time step; at the seed's it is marked slow); the a = 4, 6, 8 versions are
marked slow (``pytest -m slow``).

Tolerances on the half-turn period and the peak |F_n*| come from the resolution study
(docs/validation.md; errors at a = 3, 4, 6, 8: period +4.8, +3.8, +2.6, +2.6%; peak -1.8, -1.0,
+0.3, +0.9%), not from the runs they check. The period converges to +2.6% (a = 6 and 8 agree):
that part is the setup (walls 6a away, finite Re_p), the rest, +2.2% at a = 3 and +1.2% at a = 4,
is the resolution. A tolerance is the setup part plus twice the resolution part at that a
(2.6 + 2 x 2.2 = 7.0% at a = 3, 5.0% at a = 4, and 3% at a = 6 and 8 where the resolution part
is gone); for the peak, whose converged error is within +-1%, 1% plus twice its resolution part
|e(a) - e(6)| (5.2% at a = 3), at least 5%. The knobs of the speed-against-error study move these errors by less than the
resolution part (docs/speed-vs-error.md: 500 and 400 steps per 1/gamma, n_iter 1 and 2, float32:
period within 0.4%, peak within 0.6% of the base run), so the default profile's time step and
single pass (500 steps, n_iter 1) are held to the same a = 3 tolerances.
"""
import pytest

from solver.validation.shear import B_REF, FN_REF, HALF_PERIOD, doublet_analysis, shear_run, spin_rate

#: errors of the resolution study (period, peak |F_n*|) by sphere radius (docs/validation.md)
STUDY_ERRORS = {3: (0.048, -0.018), 4: (0.038, -0.010), 6: (0.026, 0.003), 8: (0.026, 0.009)}
#: their converged part (the setup), taken at a = 6
SETUP = STUDY_ERRORS[6]


def _tolerance(a):
    """Setup part + twice the resolution part |e(a) - e(6)| (at least 3% / 5%; module docstring)."""
    (ep, ek), (sp, sk) = STUDY_ERRORS[a], SETUP
    return max(abs(sp) + 2 * abs(ep - sp), 0.03), max(0.01 + 2 * abs(ek - sk), 0.05)


#: relative tolerances (half-turn period, peak |F_n*|) by sphere radius
TOLERANCE = {a: _tolerance(a) for a in STUDY_ERRORS}


@pytest.mark.parametrize("kind", ["sphere", "quadruplet"])
def test_sphere_and_tetrahedron_rotate_at_half_the_shear_rate(tmp_path, kind):
    ds, _ = shear_run(kind, 3, 650, 1.0, axis=(0.3, 0.4, 1.0), out_dir=str(tmp_path))
    w = spin_rate(ds)
    print(f"\n[{kind} a=3] omega/(gamma/2) = {2 * w.mean():.4f} (+- {2 * w.std():.1e})")
    assert abs(2 * w.mean() - 1) < 0.02


@pytest.mark.parametrize("T,n_iter", [pytest.param(650, 3, marks=pytest.mark.slow), (500, 1)])  # the seed's time step (slow); the default profile's
def test_doublet_in_shear_a3(tmp_path, T, n_iter):
    ds, _ = shear_run("doublet", 3, T, 8.8, axis=(1.0, 0.0, 0.0), n_iter=n_iter, out_dir=str(tmp_path))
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
    ds, _ = shear_run("doublet", a, T, 8.8, axis=(1.0, 0.0, 0.0), every=0.1, out_dir=str(tmp_path))
    B, C, t_half, peak = doublet_analysis(ds)
    print(f"\n[doublet a={a}] B = {B:.4f}; half-turn {t_half:.3f}/gamma (error {100 * (t_half / HALF_PERIOD - 1):+.1f}%); "
          f"F_n* = {C:.2f} sin 2phi; peak {peak:.2f} (error {100 * (peak / FN_REF - 1):+.1f}%)")
    tol_period, tol_peak = TOLERANCE[a]
    assert abs(t_half / HALF_PERIOD - 1) < tol_period
    assert abs(peak / FN_REF - 1) < tol_peak
