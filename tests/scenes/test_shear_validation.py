"""Resolved agglomerates in simple shear (scene couette) against creeping-flow results:
a free sphere and a tetrahedral quadruplet rotate at gamma/2; a touching doublet follows Jeffery's
orbit with Bretherton constant B = 0.592 (half-turn period 7.80/gamma) and carries the normal force
F_n = 19.2 mu gamma a^2 sin(2 phi) (physics sheet section 4c). Fast versions at a = 3; the a = 6
versions are marked slow (``pytest -m slow``).

Tolerances on the half-turn period and the peak |F_n*| come from the resolution study of
docs/validation.md (errors at a = 3, 4, 6, 8: period +4.8, +3.8, +2.6, +2.6%; peak -1.8, -1.0,
+0.3, +0.9%) and do not widen with resolution: a = 3 and 4 within 5% (period) and 5% (peak);
a = 6 and 8 within 3% and 5%. The default profile's time step and single forcing pass (500 steps
per 1/gamma, n_iter 1) are held to the same a = 3 tolerances: the speed-against-error study
(docs/speed-vs-error.md) measured +4.5% and -1.0% for them, inside the resolution error. What is left at a = 6 and 8 (+2.6% on the period) is the setup
(walls 6a away, finite Re_p), not the resolution."""
import pytest

from solver.validation.shear import B_REF, FN_REF, HALF_PERIOD, doublet_analysis, shear_run, spin_rate

#: relative tolerances (half-turn period, peak |F_n*|) by sphere radius, from the resolution study
TOLERANCE = {3: (0.05, 0.05), 4: (0.05, 0.05), 6: (0.03, 0.05), 8: (0.03, 0.05)}


@pytest.mark.parametrize("kind", ["sphere", "quadruplet"])
def test_sphere_and_tetrahedron_rotate_at_half_the_shear_rate(tmp_path, kind):
    ds, _ = shear_run(kind, 3, 650, 1.0, axis=(0.3, 0.4, 1.0), out_dir=str(tmp_path))
    w = spin_rate(ds)
    print(f"\n[{kind} a=3] omega/(gamma/2) = {2 * w.mean():.4f} (+- {2 * w.std():.1e})")
    assert abs(2 * w.mean() - 1) < 0.02


@pytest.mark.parametrize("T,n_iter", [(650, 3), (500, 1)])  # the seed's time step; the default profile's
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
