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
import survival  # noqa: E402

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
            max_overlap_over_a=("time", np.linspace(0.0, 0.004 + 0.001 * strength / 40.0, t.size)),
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
    k, exposure, iv = breakage_study.first_event_rate(*survival.cut(first, START, LENGTH))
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
    # cut to the breakable run's 20/gamma_w: the passage at 40 (30 after the start) is censored at 20
    cut = breakage_study.outlook(str(p), "tensile", 22.39, window=LENGTH)
    assert (cut["outlook_crossed"], cut["outlook_exposure"], cut["outlook_window_length"]) == (1, 104.0, 40.0)
    assert cut["outlook_rate"] == pytest.approx(1 / 104) and cut["outlook_early"] == 0


def test_the_equal_window_censors_a_passage_after_the_breakable_window():
    """Both runs' times from the end of their spin-up, cut at the shorter window: a first passage
    30/gamma_w after the start of the reference's 40/gamma_w is censored at the breakable run's 20."""
    first = np.array([12.0, np.nan, 31.0])  # a failure after the window cannot be, but is censored too
    passages = (22.387, 10.0, 40.0, np.array([14.0, 40.0, np.nan, 30.0]))
    w, (d, ev), (od, oev) = breakage_study.equal_window(first, START, LENGTH, passages)
    assert w == 20.0
    np.testing.assert_array_equal(d, [2.0, 20.0, 20.0]) and np.testing.assert_array_equal(ev, [True, False, False])
    np.testing.assert_array_equal(od, [4.0, 20.0, 20.0, 20.0])
    np.testing.assert_array_equal(oev, [True, False, False, True])  # 30 - 10 = 20: on the window's end, seen
    # a reference shorter than the breakable run cuts both at its length
    w, (d, ev), (od, oev) = breakage_study.equal_window(first, START, LENGTH, (22.387, 10.0, 15.0, passages[3]))
    assert w == 15.0 and list(d) == [2.0, 15.0, 15.0] and list(od) == [4.0, 15.0, 15.0, 15.0] and oev.sum() == 1
    w, _, none = breakage_study.equal_window(first, START, LENGTH, None)
    assert w == LENGTH and none is None


def test_the_early_failures_are_split_from_the_rest():
    d, ev = survival.cut([10.5, 11.0, 13.0, np.nan, 25.0], START, LENGTH)
    np.testing.assert_array_equal(d, [0.5, 1.0, 3.0, 20.0, 15.0])
    early, late, exposure = survival.split(d, ev)
    assert (early, late) == (2, 2) and exposure == pytest.approx(0 + 0 + 2 + 19 + 14)
    row = breakage_study.comparison((d, ev), None, LENGTH)
    assert row["failed_early"] == 2 and row["rates_differ"] == "untestable" and math.isnan(row["p_rate"])


Z95 = 1.959963984540054


def test_kaplan_meier_against_a_hand_computed_example():
    """Six parents: events at 1, 2, 3; censored at 2 (tied with an event: still at risk at 2), 4, 5.
    S = 5/6, 5/6 x 4/5, x 2/3; Greenwood's sum d / (n (n - d)) = 1/30, + 1/20, + 1/6 and the band
    S^exp(+-z sqrt(sum) / |log S|)."""
    d = np.array([1.0, 2.0, 2.0, 3.0, 4.0, 5.0])
    ev = np.array([True, True, False, True, False, False])
    km = survival.kaplan_meier(d, ev)
    for t, s, g in ((1.0, 5 / 6, 1 / 30), (2.5, 4 / 6, 1 / 30 + 1 / 20), (3.0, 4 / 9, 0.25), (5.0, 4 / 9, 0.25)):
        sigma = math.sqrt(g) / abs(math.log(s))
        got = km.at(t)
        assert got == pytest.approx((s, s ** math.exp(Z95 * sigma), s ** math.exp(-Z95 * sigma)), rel=1e-9), t
    assert km.at(0.5)[0] == 1.0 and math.isnan(km.at(0.5)[1])  # S = 1: the log-log band undefined
    assert km.at(3.0)[1] == pytest.approx(0.06619, rel=1e-3) and km.at(3.0)[2] == pytest.approx(0.78491, rel=1e-3)
    # no event at all: S = 1 throughout
    km = survival.kaplan_meier(np.full(4, 20.0), np.zeros(4, dtype=bool))
    assert km.at(20.0)[0] == 1.0 and list(km.t) == [0.0, 20.0]


def test_the_log_rank_test_against_a_hand_computed_example():
    """A: events at 1 and 3; B: an event at 2, censored at 4. Observed in A 2, expected
    2/4 + 1/3 + 1/2, variance 1/4 + 2/9 + 1/4: z = 0.7845, p = 0.4327."""
    o, e, v = 2.0, 0.5 + 1 / 3 + 0.5, 0.25 + 2 / 9 + 0.25
    p = math.erfc(abs(o - e) / math.sqrt(v) / math.sqrt(2))
    got = survival.logrank_p((np.array([1.0, 3.0]), np.array([True, True])), (np.array([2.0, 4.0]), np.array([True, False])))
    assert got == pytest.approx(p, rel=1e-9) and p == pytest.approx(0.4327, rel=1e-3)
    assert math.isnan(survival.logrank_p((np.ones(2), np.zeros(2, bool)), (np.ones(2), np.zeros(2, bool))))


def exact_rejection(mu1, mu2, e1, e2, alpha=0.05):
    """P(the conditional binomial test at ``alpha`` rejects) for counts Poisson(mu1), Poisson(mu2)
    over exposures e1, e2, by enumeration: given n = n1 + n2 (Poisson(mu1 + mu2)), n1 ~
    Binomial(n, mu1 / (mu1 + mu2)); the test rejects n1 where the Binomial(n, e1 / (e1 + e2))
    outcomes no likelier than n1 hold less than alpha."""
    from scipy import stats

    total, p0, p1 = mu1 + mu2, e1 / (e1 + e2), mu1 / (mu1 + mu2)
    out = 0.0
    for n in range(1, int(total + 12 * math.sqrt(total) + 20)):
        k = np.arange(n + 1)
        null = stats.binom.pmf(k, n, p0)
        pval = np.array([null[null <= q * (1 + 1e-7)].sum() for q in null])
        out += stats.poisson.pmf(n, total) * stats.binom.pmf(k, n, p1)[pval < alpha].sum()
    return out


def _band(p, n, tail=1e-4):
    from scipy import stats

    lo, hi = stats.binom.interval(1 - tail, n, p)
    return lo / n, hi / n


def test_the_rate_test_holds_its_size_and_has_power():
    """2000 pairs of Poisson counts at equal rates (59 parents x 10/gamma_w each, rate 0.02 per parent
    per 1/gamma_w: 11.8 events expected each): the test rejects in a fraction within the binomial
    band (two-sided 1e-4) around its exact size, which the enumeration puts at or under 5 % (an exact
    test of discrete counts is conservative: 3.0 % here, 4.1 % at 1 : 4) and not far under; the rate ratio's interval covers 1 at least as often as
    its level. With exposures 1 : 4 (the old unequal windows) the same. At a rate 3 times the other,
    it rejects as often as its exact power says (92.6 %; at twice the other, 45 %)."""
    rng = np.random.default_rng(28)
    e = 590.0
    for e2, n in ((e, 2000), (4 * e, 1000)):
        mu1, mu2 = 0.02 * e, 0.02 * e2
        size = exact_rejection(mu1, mu2, e, e2)
        assert 0.025 < size <= 0.05, size
        draws = rng.poisson((mu1, mu2), size=(n, 2))
        tests = [survival.rate_test(a, e, b, e2) for a, b in draws]
        rejected = np.mean([t.p_value < 0.05 for t in tests])
        lo, hi = _band(size, n)
        assert lo <= rejected <= hi, (e2, rejected, size)
        covered = np.mean([t.lo <= 1.0 <= t.hi for t in tests])
        assert covered >= _band(0.95, n)[0], covered
    power = exact_rejection(3 * 0.02 * e, 0.02 * e, e, e)
    assert power > 0.9, power
    draws = rng.poisson((3 * 0.02 * e, 0.02 * e), size=(400, 2))
    rejected = np.mean([survival.rate_test(a, e, b, e).p_value < 0.05 for a, b in draws])
    lo, hi = _band(power, 400)
    assert lo <= rejected <= hi, (rejected, power)
    # no event: untestable, not "no difference"
    assert math.isnan(survival.rate_test(0, e, 0, e).p_value) and survival.differ(float("nan")) == "untestable"
    assert survival.rate_test(4, e, 0, e).hi == math.inf


def test_the_log_rank_test_holds_its_size_on_exponential_survival():
    """1000 pairs of 59 parents with the same constant rate 0.05 per 1/gamma_w, censored at 10: the
    log-rank test (asymptotic, about 25 events per pair) rejects at 5 % within the binomial band."""
    rng = np.random.default_rng(5)
    rejected = []
    for _ in range(1000):
        a, b = (survival.cut(START + rng.exponential(20.0, 59), START, 10.0) for _ in range(2))
        rejected.append(survival.logrank_p(a, b) < 0.05)
    lo, hi = _band(0.05, 1000)
    assert lo <= np.mean(rejected) <= hi, np.mean(rejected)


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
        unbreakable(h).assign_attrs(code_commit="c0ffee").to_netcdf(r)
        refs.append(str(r))
        for strength, shift in ((22.39, 0.0), (10.0, -1.0)):
            p = tmp_path / f"{study.breakage_name(('quadruplet', 0.062, h), 'tensile', strength)}.nc"
            breakable(strength, h, shift=shift).assign_attrs(code_commit="beef" if h else "cafe").to_netcdf(p)
            runs.append(str(p))
    out = {"doc": str(tmp_path / "docs" / "breakage.md"), "csv": str(tmp_path / "docs" / "data" / "breakage.csv"),
           **{k: str(tmp_path / "docs" / "figures" / "breakage" / f"{k}.png")
              for k in ("intact", "survival", "fragments", "positions")}}
    breakage_study.main(runs, refs, out, CONFIG)
    df = pd.read_csv(out["csv"])
    assert len(df) == 4 and list(df.columns) == breakage_study.COLUMNS
    row = df[df.case == "brk_quadruplet_phi0.062_h0.3_t22.39"].iloc[0]
    assert row.failed_parents == 3 and row.exposure == 77.0 and row.rate == pytest.approx(3 / 77, rel=1e-5)
    assert row.rate_lo == pytest.approx(0.6187 / 77, rel=1e-3) and row.rate_hi == pytest.approx(8.767 / 77, rel=1e-3)
    # the outlook on the common window of 20/gamma_w: 1 passage (at 14) over 4 + 5 x 20
    assert row.common_window == 20.0 and row.outlook_window_length == 40.0 and row.outlook_parents == 6
    assert row.outlook_case == "quadruplet_phi0.062_h0.3" and row.outlook_rate == pytest.approx(1 / 104, rel=1e-5)
    assert row.rate_over_outlook == pytest.approx((3 / 77) / (1 / 104), rel=1e-5)
    # 3 of 4 events in the breakable run, p0 = 77 / 181: two-sided, the outcomes no likelier than 3
    pmf = [math.comb(4, j) * (77 / 181) ** j * (104 / 181) ** (4 - j) for j in range(5)]
    assert row.p_rate == pytest.approx(sum(q for q in pmf if q <= pmf[3] * (1 + 1e-9)), rel=1e-5)
    assert 0.31 < row.p_rate < 0.33 and row.rates_differ == "unresolved" and row.failed_early == 0
    # Kaplan-Meier at W = 20: 5 parents, events at 2, 15, 20 -> 4/5 x 3/4 x 2/3
    assert row.survival_end == pytest.approx(0.4, rel=1e-5) and row.outlook_survival_end == pytest.approx(5 / 6, rel=1e-5)
    assert row.intact_fraction_end == pytest.approx(0.4) and row.failures == 10 and row.failures_tensile == 7
    assert [row[f"fragments_{s}"] for s in (1, 2, 3, 4)] == [3, 1, 1, 3]
    # failures one unit earlier: exposure 77 - 3; at strength 10 the outlook has every parent at once
    early = df[df.case == "brk_quadruplet_phi0.062_h0_t10"].iloc[0]
    assert early.exposure == 74.0 and early.outlook_crossed == 6 and early.outlook_exposure == pytest.approx(6.0)
    # the first failure at 11 (1/gamma_w after the bonds became active) and every passage at 11 are early
    assert early.failed_early == 1 and early.outlook_early == 6
    assert early.rates_differ == "yes" and math.isnan(early.p_rate_after_early)  # nothing at risk after: untestable
    assert early.rates_differ_after_early == "untestable"
    # the largest overlap of each run (synthetic: 0.004 a + 0.001 a strength / 40 at the end)
    assert row.max_overlap_over_a == pytest.approx(0.004 + 0.001 * 22.39 / 40.0)
    doc = open(out["doc"]).read()
    assert f"Largest sphere overlap of any case: {0.004 + 0.001 * 22.39 / 40:.2g} a (within" in doc
    assert "## What is compared" in doc and "brk_quadruplet_phi0.062_h0.3_t22.39" in doc and "cascades" in doc
    assert "![positions of the bond failures]" in doc and "![survival of the parents" in doc
    assert "censored at W" in doc and "2 of 4 testable cases" in doc
    # provenance: the commits of both kinds of run, the settings every breakable run shares
    assert "Runs: 4 breakable runs made by commit(s) beef, cafe; their unbreakable references by c0ffee." in doc
    assert "`time.spinup` 10.0, `time.stats` 20.0" in doc and "`seed` 0." in doc
    assert set(df.code_commit) == {"beef", "cafe"} and set(df.reference_commit) == {"c0ffee"}
    assert "In the first 1/gamma_w after the bonds became active 2 of the 12 first failures" in doc
    for k in ("intact", "survival", "fragments", "positions"):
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
