"""The dry scene granular_box: the seed's check of its soft-sphere collision model (no fluid)."""
import math

import numpy as np
import pytest

from solver.run.dry import run_granular_box
from solver.scenes.granular import GranularBox, kinetic_theory_fraction_below, overlap_statistics, stiffness_factor_for
from solver.particles.interactions import InteractionParams

A = 6.0
UTAU = 0.034965


@pytest.fixture(scope="module")
def gas():
    """40 spheres, r.m.s. velocity u_tau, box of 10 a: ~2400 collision events."""
    return run_granular_box({"n_spheres": 40, "u_rms_over_utau": 1.0, "seed": 1}, n_steps=20000, sample_every=20)


@pytest.fixture(scope="module")
def slow_gas():
    """The same at r.m.s. velocity u_tau / 2."""
    return run_granular_box({"n_spheres": 40, "u_rms_over_utau": 0.5, "seed": 2}, n_steps=20000, sample_every=20)


def test_energy_conserved_over_many_collisions(gas):
    n_coll = int(gas["collisions"][-1])
    ke = gas["kinetic_energy_solids"].values
    total = ke + gas["elastic_energy_solids"].values
    free = gas["contacts_active"].values == 0
    drift_total = np.max(np.abs(total / total[0] - 1))
    drift_ke_free = np.max(np.abs(ke[free] / ke[0] - 1))
    print(f"\n[granular gas, u_rms = u_tau] {n_coll} collisions ({int(gas['collisions_ss'][-1])} ss, "
          f"{int(gas['collisions_sw'][-1])} sw); max |E/E0 - 1| = {drift_total:.2e}; "
          f"max |KE/KE0 - 1| between contacts = {drift_ke_free:.2e}; t* = {float(gas['t_star'][-1]):.2f}")
    assert n_coll >= 200
    assert int(gas["collisions_ss"][-1]) > 100 and int(gas["collisions_sw"][-1]) > 100
    assert drift_total < 0.01
    assert drift_ke_free < 0.01
    assert free.sum() > 50
    assert ke[0] == pytest.approx(0.5 * 40 * gas.attrs["m0"] * UTAU ** 2, rel=1e-12)


def test_overlap_at_rms_utau_follows_kinetic_theory(gas):
    """At r.m.s. speed u_tau the seed's spring cannot keep every overlap below 0.01 a: in a
    Maxwellian gas (component variance u_tau^2/3) the fraction of collisions with normal approach
    speed above v_c is exp(-v_c^2/(2 sigma_rel^2)), sigma_rel^2 = u_tau^2/3 (wall) or 2 u_tau^2/3
    (pair), and an overlap of 0.01 a needs v_c = (delta0 + 0.01 a)/sqrt(m_red/k)."""
    st = overlap_statistics(gas)
    pred_ss, pred_sw = kinetic_theory_fraction_below(InteractionParams(a=A, mu=1.61377, u_tau=UTAU, rho_s=2.5), UTAU)
    print(f"\n[granular gas, u_rms = u_tau] overlap < 0.01a: ss {st['ss']['fraction_below']:.3f} "
          f"(kinetic theory {pred_ss:.3f}), sw {st['sw']['fraction_below']:.3f} (kinetic theory {pred_sw:.3f}); "
          f"largest overlap ss {st['ss']['max_overlap_over_a']:.4f}a, sw {st['sw']['max_overlap_over_a']:.4f}a")
    assert st["ss"]["fraction_below"] == pytest.approx(pred_ss, abs=0.03)
    assert st["sw"]["fraction_below"] == pytest.approx(pred_sw, abs=0.05)
    assert st["all"]["max_overlap_over_a"] < 0.05


def test_overlap_below_001a_in_99_percent_of_contacts(slow_gas):
    st = overlap_statistics(slow_gas)
    print(f"\n[granular gas, u_rms = u_tau/2] {st['ss']['n_events']} ss and {st['sw']['n_events']} sw events; "
          f"overlap < 0.01a in {st['ss']['fraction_below']:.4f} (ss) and {st['sw']['fraction_below']:.4f} (sw); "
          f"largest ss {st['ss']['max_overlap_over_a']:.4f}a, sw {st['sw']['max_overlap_over_a']:.4f}a")
    assert st["ss"]["n_events"] > 200 and st["sw"]["n_events"] > 200
    assert st["ss"]["fraction_below"] >= 0.99
    assert st["sw"]["fraction_below"] >= 0.99
    total = slow_gas["kinetic_energy_solids"].values + slow_gas["elastic_energy_solids"].values
    assert np.max(np.abs(total / total[0] - 1)) < 0.01


def test_stiffer_spring_from_kinetic_theory_meets_99_percent_at_rms_utau():
    """The seed's k is set for spheres moving at u_tau (head-on at u_tau the overlap stays below
    0.01 a, see the two-sphere tests), not for a Maxwellian gas at r.m.s. u_tau, whose fast tail
    overlaps more (test above). The stiffness for which kinetic theory predicts 99% below 0.01 a
    gives it in the gas."""
    base = InteractionParams(a=A, mu=1.61377, u_tau=UTAU, rho_s=2.5, lubrication=False)
    factor = stiffness_factor_for(base, UTAU, fraction=0.99)
    assert factor == pytest.approx(2.256, rel=1e-3)  # k = 3.0 x the seed's (sphere-wall binds)
    ip = InteractionParams(a=A, mu=1.61377, u_tau=UTAU, rho_s=2.5, lubrication=False,
                           lubrication_wall=False, stiffness_factor=1.2 * factor)
    ds = run_granular_box({"n_spheres": 40, "u_rms_over_utau": 1.0, "seed": 1}, n_steps=20000,
                          sample_every=20, iparams=ip)
    st = overlap_statistics(ds)
    pred_ss, pred_sw = kinetic_theory_fraction_below(ip, UTAU)
    print(f"\n[granular gas, u_rms = u_tau, stiffness_factor {ip.stiffness_factor:.3f}] {st['ss']['n_events']} ss and "
          f"{st['sw']['n_events']} sw events; below 0.01a: ss {st['ss']['fraction_below']:.4f} (theory {pred_ss:.4f}), "
          f"sw {st['sw']['fraction_below']:.4f} (theory {pred_sw:.4f}); largest {st['all']['max_overlap_over_a']:.4f}a")
    assert st["ss"]["n_events"] > 200 and st["sw"]["n_events"] > 200
    assert st["ss"]["fraction_below"] >= 0.99 and st["sw"]["fraction_below"] >= 0.99
    total = ds["kinetic_energy_solids"].values + ds["elastic_energy_solids"].values
    assert np.max(np.abs(total / total[0] - 1)) < 0.01


def test_dataset_metadata(gas):
    for name in ("kinetic_energy_solids", "max_overlap_over_a", "collisions", "collisions_ss",
                 "collisions_sw", "t_star", "elastic_energy_solids", "event_max_overlap_over_a"):
        assert "units" in gas[name].attrs and "long_name" in gas[name].attrs, name
    assert gas["kinetic_energy_solids"].dims == ("time",)
    assert gas["event_kind"].dims == ("event",)
    assert np.all(np.diff(gas["collisions"].values) >= 0)
    gamma_w = UTAU ** 2 / 1.61377
    np.testing.assert_allclose(gas["t_star"].values, gas["lattice_time"].values * gamma_w, rtol=1e-12)
    assert gas.attrs["param_n_spheres"] == 40 and gas.attrs["scene"] == "granular_box"
    assert gas.attrs["dt"] == pytest.approx(0.05 * math.pi * math.sqrt(gas.attrs["m0"] / gas.attrs["k"]))
    # the sampled overlap never exceeds the largest event overlap
    assert float(gas["max_overlap_over_a"].max()) <= float(gas["event_max_overlap_over_a"].max()) + 1e-15
    with pytest.raises(ValueError):
        run_granular_box({"n_sphere": 3}, n_steps=1)


# ---------------------------------------------------------------------------------------------
# two-sphere collisions
# ---------------------------------------------------------------------------------------------
def collide(speed_over_utau, b_over_a):
    """Two spheres, relative speed V along x, impact parameter b, in a box far from the walls.
    Returns the state before and after and the closest approach."""
    V = speed_over_utau * UTAU
    centre = np.array([7 * A, 4 * A, 4 * A])
    d0 = 2 * A + 0.015 * A + 0.2 * A
    b = b_over_a * A
    off = np.array([math.sqrt(d0 ** 2 - b ** 2), b, 0.0])
    pos = np.array([centre - 0.5 * off, centre + 0.5 * off])
    vel = np.array([[0.5 * V, 0, 0], [-0.5 * V, 0, 0]])
    box = GranularBox({"box_over_a": [14, 8, 8]}, positions=pos, velocities=vel)
    before = dict(P=box.vel.sum(0), KE=box.kinetic_energy(), r12=box.pos[0] - box.pos[1], u12=box.vel[0] - box.vel[1])
    s_min, apse, started, wall = np.inf, None, False, 0
    for _ in range(20000):
        box.step()
        r12 = box.pos[0] - box.pos[1]
        s = np.linalg.norm(r12) - 2 * A
        if s < s_min:
            s_min, apse = s, r12 / np.linalg.norm(r12)
        wall += box.stats.n_contacts_sw
        started |= box.stats.n_contacts_ss > 0
        if started and s > 0.2 * A:
            break
    after = dict(P=box.vel.sum(0), KE=box.kinetic_energy(), r12=box.pos[0] - box.pos[1], u12=box.vel[0] - box.vel[1])
    return box, before, after, s_min, apse, wall


@pytest.mark.parametrize("speed", [1, 3, 10])
@pytest.mark.parametrize("b_over_a", [0.0, 1.2], ids=["head-on", "glancing"])
def test_two_sphere_collision(speed, b_over_a):
    box, bef, aft, s_min, apse, wall = collide(speed, b_over_a)
    ip = box.iparams
    overlap = max(0.0, -s_min) / A
    dke = aft["KE"] / bef["KE"] - 1
    # momentum (exact: pairwise equal and opposite forces)
    np.testing.assert_allclose(aft["P"], bef["P"], atol=1e-15)
    # elastic: kinetic energy recovered to O(dt^2)
    assert abs(dke) < 5e-3
    # frictionless and central: relative angular momentum conserved, motion stays in its plane
    L0 = np.cross(bef["r12"], bef["u12"])
    L1 = np.cross(aft["r12"], aft["u12"])
    np.testing.assert_allclose(L1, L0, atol=1e-12 * max(1.0, np.abs(L0).max()))
    assert abs(aft["u12"][2]) < 1e-15
    # the velocity change is along the line of centres at closest approach: the tangential
    # component (with respect to that line) is unchanged
    du = aft["u12"] - bef["u12"]
    t_change = np.linalg.norm(du - (du @ apse) * apse) / np.linalg.norm(bef["u12"])
    assert t_change < 5e-3
    if b_over_a == 0.0:
        # maximum compression of the linear spring: V sqrt(m_red / k)
        comp = ip.delta0_ss - s_min
        assert comp == pytest.approx(speed * UTAU * math.sqrt(0.5 * ip.m0 / ip.k), rel=0.01)
        np.testing.assert_allclose(aft["u12"], -bef["u12"], rtol=0.01)
    assert len(box.events.kind) == 1 and wall == 0
    print(f"\n[collision {speed} u_tau, b = {b_over_a} a] overlap {overlap:.4f} a, "
          f"KE change {dke:.1e}, tangential change {t_change:.1e}")
    if speed == 1:
        assert overlap < 0.01
    else:
        assert np.isfinite(overlap) and overlap < 0.15


def test_the_granular_box_runs_on_the_one_time_loop_and_resumes_bitwise(tmp_path, cli):
    """Through the CLI: the dry box stopped part way and resumed (a new process) writes the same
    file as the uninterrupted run, events and Verlet-list rebuilds included."""
    spec = {"scene": "granular_box", "agglomerate": "sphere", "n_agglomerates": 12, "box_over_a": [8, 8, 8],
            "resolution": {"a": 3, "steps_per_shear_time": 660}, "time": {"spinup": 0.0, "stats": 2.0},
            "sampling": {"every": 0.1}}
    import yaml
    import xarray as xr
    (tmp_path / "box.yaml").write_text(yaml.safe_dump(spec))
    r = cli("run", "box.yaml", "--out", "whole.nc", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    r = cli("run", "box.yaml", "--out", "part.nc", "--stop-after-steps", 700, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "part.nc.ckpt.npz").exists()
    r = cli("run", "box.yaml", "--out", "part.nc", "--resume", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    with xr.open_dataset(tmp_path / "whole.nc") as a, xr.open_dataset(tmp_path / "part.nc") as b:
        assert a.attrs["status"] == b.attrs["status"] == "complete"
        assert int(a.collisions[-1]) > 20 and a.sizes["event"] == int(a.collisions[-1])
        assert set(a.data_vars) == set(b.data_vars)
        for v in list(a.data_vars) + ["t_star"]:
            assert np.array_equal(a[v].values, b[v].values), v
