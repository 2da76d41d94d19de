"""The breakage study with finite-strength bonds (target ``breakage``): Garwood's Poisson interval,
the cases of ``config/breakage.yaml`` and their validation, the report on synthetic netCDF files
with known failure times (so the rates are known exactly), and the dry run of the target."""
import math
import os
import sys

import numpy as np
import pandas as pd
import pytest
import xarray as xr
import yaml

from solver.case import settings
from solver.stats import uncertainty
from tests.workflow import synth
from tests.workflow.test_workflow import scheduled, snakemake

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
import breakage_study  # noqa: E402
import study  # noqa: E402

with open(os.path.join(ROOT, "config", "breakage.yaml")) as fh:
    CONFIG = yaml.safe_load(fh)
with open(os.path.join(ROOT, "config", "config.yaml")) as fh:
    DEFAULT = yaml.safe_load(fh)


# -- Garwood's interval -----------------------------------------------------------------------------
@pytest.mark.parametrize("k, lo, hi", [(0, 0.0, 3.689), (1, 0.0253, 5.572), (2, 0.2422, 7.225),
                                       (10, 4.795, 18.39), (100, 81.36, 121.6)])
def test_poisson_interval_known_values(k, lo, hi):
    for exposure in (1.0, 250.0):
        iv = uncertainty.poisson_rate_interval(k, exposure)
        assert iv.value == pytest.approx(k / exposure)
        assert iv.lo * exposure == pytest.approx(lo, rel=1e-3, abs=1e-12)
        assert iv.hi * exposure == pytest.approx(hi, rel=1e-3)
    assert uncertainty.poisson_rate_interval(0, 1.0).hi == pytest.approx(-math.log(0.025), rel=1e-10)
    # at 90 %: k = 0 -> upper -ln(0.05)
    assert uncertainty.poisson_rate_interval(0, 2.0, level=0.90).hi == pytest.approx(-math.log(0.05) / 2, rel=1e-10)


def test_poisson_interval_refuses_bad_counts_and_gives_nan_without_exposure():
    with pytest.raises(ValueError, match="k = -1"):
        uncertainty.poisson_rate_interval(-1, 1.0)
    with pytest.raises(ValueError, match="k = 1.5"):
        uncertainty.poisson_rate_interval(1.5, 1.0)
    assert all(math.isnan(v) for v in uncertainty.poisson_rate_interval(3, 0.0))


def _pmf(k, mu):
    return math.exp(-mu + k * math.log(mu) - math.lgamma(k + 1))


def test_poisson_interval_covers_at_least_its_level():
    """Exact coverage (sum of the Poisson probabilities of the counts whose interval holds mu) on a
    grid of mu, and the coverage of simulated Poisson counts."""
    cache = {}

    def iv(k):
        if k not in cache:
            cache[k] = uncertainty.poisson_rate_interval(int(k), 1.0)
        return cache[k]

    for mu in np.geomspace(0.05, 60.0, 40):
        ks = range(int(mu + 12 * math.sqrt(mu) + 15))
        cover = sum(_pmf(k, mu) for k in ks if iv(k).lo <= mu <= iv(k).hi)
        assert cover >= 0.95 - 1e-9, (mu, cover)
    rng = np.random.default_rng(7)
    for mu in (0.5, 3.0, 12.0, 40.0):
        draws = rng.poisson(mu, 4000)
        cover = np.mean([iv(k).lo <= mu <= iv(k).hi for k in draws])
        assert cover >= 0.94, (mu, cover)  # >= 0.95 exactly; Monte Carlo noise ~0.004
        if mu >= 3:
            assert cover <= 0.99, (mu, cover)  # conservative, not vacuous


# -- the cases --------------------------------------------------------------------------------------
def test_every_point_with_every_strength_of_its_agglomerate():
    cases = study.breakage_cases(CONFIG)
    assert len(cases) == 12
    assert {"brk_quadruplet_phi0.062_h0.3_t22.39", "brk_quadruplet_phi0.062_h0_t10",
            "brk_doublet_phi0.062_h0_t6.31", "brk_doublet_phi0.062_h0.3_t19.95"} <= set(cases)
    profile = DEFAULT["profile"]
    for name, (raw, threads) in cases.items():
        assert raw["bonds"] == {"tensile": float(name.rsplit("_t", 1)[1])}
        assert {k: v for k, v in raw.items() if k not in ("bonds", "time", "sampling", *study.AXES, "scene")} == \
            {k: v for k, v in profile.items() if k not in ("time", "sampling")}
        assert raw["time"] == {"spinup": 10, "stats": 10} and raw["sampling"]["snapshots"] == [20.0]
        assert raw["sampling"]["every"] == profile["sampling"]["every"] and threads == 1
        assert raw["phi"] == 0.062 and raw["h_over_H"] in (0.0, 0.3)
    # a valid case, bonds included
    raw = cases["brk_quadruplet_phi0.062_h0.3_t22.39"][0]
    s = settings.from_case(raw)
    assert s.time.stats == 10 and s.bonds.tensile == 22.39 and s.bonds.active
    assert study.breakage_references(CONFIG) == {
        "quadruplet_phi0.062_h0": ("quadruplet", 0.062, 0.0), "quadruplet_phi0.062_h0.3": ("quadruplet", 0.062, 0.3),
        "doublet_phi0.062_h0": ("doublet", 0.062, 0.0), "doublet_phi0.062_h0.3": ("doublet", 0.062, 0.3)}


def test_a_point_without_strengths_is_refused_naming_it():
    bad = dict(CONFIG, points=CONFIG["points"] + [["triplet", 0.062, 0.0]])
    with pytest.raises(ValueError, match="strengths.*triplet"):
        study.breakage_cases(bad)


def _schema_error(config):
    from snakemake.exceptions import WorkflowError
    from snakemake.utils import validate

    with pytest.raises(WorkflowError) as err:
        validate(config, os.path.join(ROOT, "workflow", "schemas", "breakage.schema.yaml"))
    return str(err.value)


@pytest.mark.parametrize("edit, words", [
    (lambda c: c["strengths"].update(quadruplet=[10.0, -22.39]), ["-22.39", "quadruplet"]),
    (lambda c: c["strengths"].update(doublet=["strong"]), ["strong", "doublet"]),
    (lambda c: c["strengths"].update(dublet=[6.31]), ["dublet"]),
    (lambda c: c.update(mode="tensil"), ["tensil", "mode"]),
])
def test_the_schema_names_a_bad_key(edit, words):
    config = yaml.safe_load(yaml.safe_dump(CONFIG))
    edit(config)
    msg = _schema_error(config)
    for w in words:
        assert w in msg, msg


# -- synthetic runs with known failures -----------------------------------------------------------
START, LENGTH = 10.0, 20.0
#: (parent, bond of that parent, failure t*, mode code); parents 2 and 4 stay intact
FAILURES = [(0, 0, 12.0, 1), (0, 1, 15.0, 3), (1, 0, 25.0, 1), (1, 1, 25.0, 1), (1, 2, 25.0, 4),
            (3, 0, 30.0, 2), (3, 1, 30.0, 1), (3, 2, 30.0, 1), (3, 3, 30.0, 1), (3, 4, 30.0, 1)]
#: parents' first failures 12, 25, 30: k = 3 over 2 + 15 + 20 + 20 + 20 = 77 parent x 1/gamma_w
K, EXPOSURE = 3, 77.0
#: bodies at the end: 0 whole (2 of 6 bonds lost), 1 -> 3 + 1, 3 -> 2 + 1 + 1, 2 and 4 whole
FRAGMENTS = {1: 3, 2: 1, 3: 1, 4: 3}


def breakable(strength=22.39, h_over_H=0.3, n_agg=5, failures=FAILURES, shift=0.0):
    per = synth.CONTACTS_PER["quadruplet"]
    nc, ns = per * n_agg, 4 * n_agg
    t = np.arange(0.0, START + LENGTH + 1e-9, 0.5)
    fail_t = np.full(nc, np.nan)
    mode = np.zeros(nc, dtype=np.int8)
    pos = np.full((nc, 3), np.nan)
    for i, (p, b, tf, m) in enumerate(failures):
        c = p * per + b
        fail_t[c], mode[c] = tf + shift, m
        pos[c] = (5.0 + 10 * i, 3.0, 2.0 + i)
    intact = (~(t[:, None] >= fail_t[None, :])).astype(np.int8)
    frag = np.zeros((t.size, 4), dtype=np.int64)
    frag[:, 3] = n_agg
    frag[-1] = [FRAGMENTS.get(s, 0) for s in (1, 2, 3, 4)] if n_agg == 5 else frag[-1]
    fn = np.where(intact == 1, 1.0, np.nan)
    return xr.Dataset(
        dict(
            t_star=("time", t),
            contact_agglomerate=("contact", np.repeat(np.arange(n_agg), per)),
            Fn_star=(("time", "contact"), fn),
            bond_intact=(("time", "contact"), intact),
            bond_failure_t_star=("contact", fail_t),
            bond_failure_mode=("contact", mode),
            bond_failure_Fn_star=("contact", np.where(mode > 0, strength, np.nan)),
            bond_failure_Ft_star=("contact", np.where(mode > 0, 1.0, np.nan)),
            bond_failure_moment_star=("contact", np.where(mode > 0, 0.5, np.nan)),
            bond_failure_position=(("contact", "vec"), pos),
            body_of_sphere=(("time", "sphere"), np.tile(np.repeat(np.arange(n_agg), 4), (t.size, 1))),
            fragment_count=(("time", "fragment_size"), frag),
            first_passage_tensile=(("threshold", "agglomerate"), np.full((synth.THRESHOLDS.size, n_agg), np.nan)),
        ),
        coords=dict(fragment_size=("fragment_size", [1, 2, 3, 4]), threshold=("threshold", synth.THRESHOLDS),
                    x=("x", np.arange(120) + 0.5), z=("z", np.arange(60) + 0.5), vec=("vec", [0, 1, 2]),
                    sphere=("sphere", np.arange(ns))),
        attrs=dict(status="complete", case_agglomerate="quadruplet", case_phi=0.062, case_h_over_H=h_over_H,
                   case_yaml=yaml.safe_dump(dict(agglomerate="quadruplet", phi=0.062, h_over_H=h_over_H, seed=0,
                                                 time=dict(spinup=START, stats=LENGTH), statistics=dict(block=1.0),
                                                 bonds=dict(tensile=strength))),
                   case_bonds_tensile=strength, spinup_end_t_star=START, stats_t_star=LENGTH, L=120.0, H=60.0,
                   n_agglomerates=n_agg),
    )


def unbreakable(h_over_H=0.3):
    """The default study's run of the point: 6 parents, window [10, 50]; at the threshold
    10^(27/20) = 22.387 parents 0 and 1 first reach it at 14 and 40 (k = 2, exposure 4 + 30 + 4 x 40)."""
    ds = synth.dataset(agglomerate="quadruplet", phi=0.062, h_over_H=h_over_H, n_agg=6, spinup=10.0, stats=40.0, T=10)
    fp = np.full((synth.THRESHOLDS.size, 6), np.nan)
    fp[:27, :] = 11.0  # lower thresholds: every parent at once
    fp[27, :2] = (14.0, 40.0)
    return ds.assign(first_passage_tensile=(("threshold", "agglomerate"), fp))


def test_the_measured_rate_counts_first_failures_over_intact_time():
    ds = breakable()
    n = breakage_study.n_parents(ds)
    first = breakage_study.parent_failure_times(ds.bond_failure_t_star.values, ds.contact_agglomerate.values, n)
    np.testing.assert_array_equal(first, [12.0, 25.0, np.nan, 30.0, np.nan])
    k, exposure, iv = breakage_study.measured_rate(first, START, LENGTH)
    assert (k, exposure) == (K, EXPOSURE) and iv.value == pytest.approx(3 / 77)
    ref = uncertainty.poisson_rate_interval(3, 77.0)
    assert (iv.lo, iv.hi) == (ref.lo, ref.hi) and iv.lo * 77 == pytest.approx(0.6187, rel=1e-3)
    t, frac = breakage_study.intact_curve(ds)
    assert frac[0] == 1.0 and frac[-1] == pytest.approx(2 / 5)
    assert frac[t == 12.0][0] == pytest.approx(4 / 5) and frac[t == 29.5][0] == pytest.approx(3 / 5)
    assert breakage_study.fragments_end(ds) == FRAGMENTS
    assert breakage_study.failures_by_mode(ds) == {"tensile": 7, "compressive": 1, "tangential": 1, "moment": 1}


def test_the_outlook_at_the_strength_from_the_unbreakable_run(tmp_path):
    p = tmp_path / "quadruplet_phi0.062_h0.3.nc"
    unbreakable().to_netcdf(p)
    out = breakage_study.outlook(str(p), "tensile", 22.39)
    assert out["outlook_threshold"] == pytest.approx(10 ** (27 / 20))
    assert (out["outlook_crossed"], out["outlook_exposure"], out["outlook_window_length"]) == (2, 194.0, 40.0)
    assert out["outlook_rate"] == pytest.approx(2 / 194)
    ref = uncertainty.poisson_rate_interval(2, 194.0)
    assert (out["outlook_lo"], out["outlook_hi"]) == pytest.approx((ref.lo, ref.hi))
    assert math.isnan(breakage_study.outlook(str(p), "tensile", 23.0)["outlook_rate"])  # not a recorded threshold


def test_the_ridge_outline_as_the_solver_places_it():
    ds = breakable(h_over_H=0.3)
    assert breakage_study.ridge_outline(ds) == [(54, 66, 0, 18)]  # w = 12 of L = 120 centred, h = 18 of H = 60
    assert breakage_study.ridge_outline(ds.assign_attrs(ridge_h=5, ridge_w=10, case_contraction="symmetric")) == \
        [(55, 65, 0, 5), (55, 65, 55, 60)]
    assert breakage_study.ridge_outline(breakable(h_over_H=0.0)) == []


def test_the_report_on_synthetic_runs(tmp_path):
    runs, refs = [], []
    for h in (0.0, 0.3):
        r = tmp_path / f"{study.case_id('quadruplet', 0.062, h)}.nc"
        unbreakable(h).to_netcdf(r)
        refs.append(str(r))
        for strength, shift in ((22.39, 0.0), (10.0, -1.0)):
            p = tmp_path / f"{study.breakage_name(('quadruplet', 0.062, h), 'tensile', strength)}.nc"
            breakable(strength, h, shift=shift).to_netcdf(p)
            runs.append(str(p))
    out = {"doc": str(tmp_path / "docs" / "breakage.md"), "csv": str(tmp_path / "docs" / "data" / "breakage.csv"),
           **{k: str(tmp_path / "docs" / "figures" / "breakage" / f"{k}.png") for k in ("intact", "fragments", "positions")}}
    breakage_study.main(runs, refs, out, CONFIG)
    df = pd.read_csv(out["csv"])
    assert len(df) == 4 and list(df.columns) == breakage_study.COLUMNS
    row = df[df.case == "brk_quadruplet_phi0.062_h0.3_t22.39"].iloc[0]
    assert row.failed_parents == 3 and row.exposure == 77.0 and row.rate == pytest.approx(3 / 77, rel=1e-5)
    assert row.rate_lo == pytest.approx(0.6187 / 77, rel=1e-3) and row.rate_hi == pytest.approx(8.767 / 77, rel=1e-3)
    assert row.outlook_case == "quadruplet_phi0.062_h0.3" and row.outlook_rate == pytest.approx(2 / 194, rel=1e-5)
    assert row.rate_over_outlook == pytest.approx((3 / 77) / (2 / 194), rel=1e-5)
    assert row.intact_fraction_end == pytest.approx(0.4) and row.failures == 10 and row.failures_tensile == 7
    assert [row[f"fragments_{s}"] for s in (1, 2, 3, 4)] == [3, 1, 1, 3]
    # failures one unit earlier: exposure 77 - 3; at strength 10 the outlook has every parent at once
    early = df[df.case == "brk_quadruplet_phi0.062_h0_t10"].iloc[0]
    assert early.exposure == 74.0 and early.outlook_crossed == 6 and early.outlook_exposure == pytest.approx(6.0)
    doc = open(out["doc"]).read()
    assert "## What is compared" in doc and "brk_quadruplet_phi0.062_h0.3_t22.39" in doc and "cascades" in doc
    assert "![positions of the bond failures]" in doc
    for k in ("intact", "fragments", "positions"):
        assert open(out[k], "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_reference_of_other_settings_is_refused_naming_both_files(tmp_path):
    """The breakable run and the unbreakable reference must share every resolved setting but the
    bonds and the window: a reference of another seed is refused."""
    r = tmp_path / f"{study.case_id('quadruplet', 0.062, 0.3)}.nc"
    other = unbreakable(0.3)
    case = yaml.safe_load(other.attrs["case_yaml"])
    other.attrs["case_yaml"] = yaml.safe_dump({**case, "seed": 5})
    other.to_netcdf(r)
    p = tmp_path / "brk_quadruplet_phi0.062_h0.3_t22.39.nc"
    breakable().to_netcdf(p)
    with pytest.raises(ValueError, match=r"unbreakable reference.*seed: 0 against 5") as err:
        breakage_study.table([str(p)], "tensile", {r.name[:-3]: str(r)})
    assert str(p) in str(err.value) and str(r) in str(err.value)


def test_a_run_without_bonds_is_refused_naming_the_file(tmp_path):
    p = tmp_path / "brk_x.nc"
    synth.dataset().to_netcdf(p)
    with pytest.raises(ValueError, match="brk_x.nc.*bond_failure_t_star"):
        breakage_study.case_row(str(p), "tensile", {})


# -- the workflow -----------------------------------------------------------------------------------
def test_the_dry_run_lists_the_breakage_cases_and_the_default_runs_they_need(tmp_path):
    r = snakemake(tmp_path, DEFAULT, "-n", "--cores", "2", "breakage")
    assert r.returncode == 0, r.stdout + r.stderr
    names = scheduled(r.stdout)
    expected = set(study.breakage_cases(CONFIG)) | set(study.breakage_references(CONFIG))
    assert len(names) == 16 and set(names) == expected
    assert len(scheduled(r.stdout, "breakage")) == 1 and len(scheduled(r.stdout, "warmup_breakage")) == 1
    assert not scheduled(r.stdout, "breakage_outlook")
    assert not (tmp_path / "results").exists()


def test_a_bad_strength_stops_the_workflow_naming_the_key(tmp_path):
    bad = yaml.safe_load(yaml.safe_dump(CONFIG))
    bad["strengths"]["quadruplet"] = [10.0, 0.0, 39.81]
    path = tmp_path / "breakage.yaml"
    path.write_text(yaml.safe_dump(bad))
    r = snakemake(tmp_path, dict(DEFAULT, breakage_file=str(path)), "-n", "--cores", "1", "breakage")
    assert r.returncode != 0
    assert "quadruplet" in r.stdout + r.stderr and "strengths" in r.stdout + r.stderr, r.stdout + r.stderr
    assert not (tmp_path / "results").exists()
