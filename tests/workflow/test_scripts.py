"""Table, breakage and figure scripts on small synthetic netCDF files (the contract in docs)."""
import os
import sys

import numpy as np
import pandas as pd
import pytest

from tests.workflow import synth

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
import breakage  # noqa: E402
import figures  # noqa: E402
import ncread  # noqa: E402
import study  # noqa: E402
import tables  # noqa: E402
from solver.stats import contact_statistics as statistics  # noqa: E402

SHAPES = ("doublet", "triplet", "quadruplet")
PHIS = (0.031, 0.062, 0.093)
GEOMS = (0.0, 0.2, 0.3)
AXES = dict(agglomerate=list(SHAPES), phi=list(PHIS), h_over_H=list(GEOMS))


def width_of(shape, phi, h):
    """A world in which every finding of the seed holds."""
    return 2.0 + 40 * phi + {"doublet": 0.0, "triplet": 1.0, "quadruplet": 1.2}[shape] + 6 * h


R = 3  # replicas per point, as the default study


def replica_files(d, shape, phi, h, replicas=R, seed0=0, **kw):
    """The replicas of one synthetic point, named as the workflow names them, distinct seeds."""
    name = study.case_id(shape, phi, h)
    return [str(synth.write(d / f"{study.replica_name(name, k)}.nc", agglomerate=shape, phi=phi, h_over_H=h,
                            seed=seed0 + k, **kw)) for k in range(1, replicas + 1)]


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """The 27 points of the study, three replicas each."""
    d = tmp_path_factory.mktemp("runs")
    paths = []
    for i, (shape, phi, h) in enumerate(study.study_points(AXES)):
        tail = "exponential" if (h == 0.3 and shape != "doublet") else "gaussian"
        paths += replica_files(d, shape, phi, h, seed0=10 * i, width=width_of(shape, phi, h), tail=tail)
    return paths


@pytest.fixture(scope="module")
def tables_out(grid, tmp_path_factory):
    """The files of ``tables.main`` on the synthetic study."""
    d = tmp_path_factory.mktemp("tables")
    out = {k: str(d / f"{k}.{k.split('_')[-1]}") for k in ("summary_csv", "summary_md", "runs_csv", "trends_csv",
                                                            "trends_md", "trends_detail_csv")}
    tables.main(grid, out)
    return out


def test_percentiles_of_a_histogram():
    edges = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    counts = np.array([1.0, 1.0, 1.0, 1.0])
    assert ncread.percentiles(edges, counts, [0, 25, 50, 100]) == pytest.approx([0.0, 1.0, 2.0, 4.0])
    assert np.isnan(ncread.percentiles(edges, np.zeros(4), [50])[0])


def test_tail_fit_tells_gaussian_from_exponential():
    x = np.linspace(-30, 30, 121)
    gauss = np.exp(-x**2 / (2 * 4.0**2))
    lap = np.exp(-np.abs(x) / 3.0)
    better, scale, *_ = ncread.tail_fit(x, gauss, 5.0, "high", 0.0)
    assert better == "gaussian" and scale == pytest.approx(4.0, rel=1e-6)
    better, scale, *_ = ncread.tail_fit(x, lap, -5.0, "low", 0.0)
    assert better == "exponential" and scale == pytest.approx(3.0, rel=1e-6)
    assert ncread.tail_fit(x, np.zeros_like(x), 5.0, "high", 0.0)[0] == "undetermined"


def test_summary_rows(grid):
    df = tables.runs(grid)
    assert len(df) == 27 * R
    row = df[df.case == "quadruplet_phi0.062_h0"].iloc[0]
    assert row.contacts == 60 and row.n_agglomerates == 10 and row.status == "complete"
    assert row.samples == row.contacts * row.stats_steps
    assert row.Fn_mean == pytest.approx(1.0, abs=0.5)
    assert row.Fn_std == pytest.approx(width_of("quadruplet", 0.062, 0.0), rel=0.1)
    assert row.Fn_min <= row.Fn_p01 <= row.Fn_p50 <= row.Fn_p99 <= row.Fn_max
    assert row.collisions_per_agglomerate_per_shear_time == pytest.approx(7 / 10 / 20.0)
    assert df[df.case == "quadruplet_phi0.093_h0.3"].iloc[0].tensile_tail == "exponential"
    # intervals: independent draws, so one block per batch, 20 batches; each holds its value
    assert row.block == 1.0 and row.n_batches == 20 and row.interval_dof == 19 and row.batch == 1.0
    assert row.tau_int == pytest.approx(0.05, rel=0.5)  # white samples every 0.05 / gamma_w
    for name in statistics.STAT_NAMES:
        c = tables.column(name)
        if name in ("p0_1", "p99_9", "width_0_1_99_9"):  # 3000 values per batch: 3 beyond 0.1 %
            assert np.isnan(row[f"{c}_lo"]) and np.isnan(row[f"{c}_hi"]), c
        else:
            assert row[f"{c}_lo"] <= row[c] <= row[f"{c}_hi"], c
    assert row.Fn_std_lo < width_of("quadruplet", 0.062, 0.0) < row.Fn_std_hi
    assert row.Fn_mean_lo < 1.0 < row.Fn_mean_hi
    lap = df[df.case.str.startswith("quadruplet_phi0.093_h0.3")]
    # an exponential tail: at least two of the three replicas' 95 % intervals hold 1 (P = 0.993)
    assert ((lap.tail_shape_tensile_lo < 1.0) & (1.0 < lap.tail_shape_tensile_hi)).sum() >= 2
    assert row.tail_shape_tensile_hi < 1.0  # a Gaussian one
    assert (df.stationary == "yes").mean() > 0.8  # stationary by construction (family-wise 5 % false alarms)
    # counted events: episodes above 10 of Gaussian F_n* of width 5.5 (z = 1.6) at 50 steps per 1/gamma_w
    assert 0 < row.rate_gt10 < 50 and row.rate_gt80 == 0
    assert row.blockmax_abs_mean >= max(row.blockmax_tensile_mean, row.blockmax_compressive_mean)
    assert row.blockmax_tensile_mean < row.Fn_max and row.blockmax_tensile_p90 >= row.blockmax_tensile_mean - 1e-9


def test_point_summary_has_an_interval_for_every_statistic_from_the_replicas(grid):
    """One row per point: the replica count, the seeds, and every statistic, event rate and block
    maximum with its Student-t interval across the replicas (R - 1 degrees of freedom)."""
    from solver.stats import replicas

    runs = tables.runs(grid)
    df = tables.summary(runs)
    assert len(df) == 27 and (df.replicas == R).all() and (df.interval_dof == R - 1).all()
    assert (df.interval_from == f"replicas (Student t, {R - 1} dof)").all()
    row = df[df.case == "quadruplet_phi0.062_h0"].iloc[0]
    assert row.seeds == ",".join(str(10 * 21 + k) for k in (1, 2, 3))  # point 21 of the axes, seeds 211-213
    mine = runs[runs.case.str.startswith("quadruplet_phi0.062_h0") & (runs.h_over_H == 0)]
    for name in replicas.POINT_NAMES:
        c = tables.column(name)
        if row[c] == 0:  # no such events at width 5.5 (beyond 30 or 60): the error of one event remains
            assert name.startswith(("P_", "rate_")) and row[f"{c}_lo"] == 0 and row[f"{c}_hi"] > 0, c
            continue
        assert row[f"{c}_lo"] < row[c] < row[f"{c}_hi"], c
        assert row[c] == pytest.approx(mine[c].mean(), rel=1e-9), c  # the replica mean
    assert row.Fn_std_lo < width_of("quadruplet", 0.062, 0.0) < row.Fn_std_hi


def test_one_replica_gives_no_interval_and_untestable_verdicts(tmp_path):
    paths = [p for phi in (0.031, 0.062) for p in replica_files(tmp_path, "quadruplet", phi, 0.0, replicas=1,
                                                                 width=width_of("quadruplet", phi, 0.0))]
    df = tables.summary(paths)
    assert (df.replicas == 1).all() and df.interval_from.str.startswith("none: one run").all()
    assert df.Fn_std_lo.isna().all()
    det = tables.trend_details(df)
    assert len(det) and (det.verdict == "untestable").all()
    assert "0 yes, 0 no, 0 unresolved, 1 untestable of 1" in tables.trends(df, det).all_cases.tolist()


def test_runs_of_different_settings_are_not_compared(tmp_path):
    """Replicas that differ in a setting, a seed used twice, and two points compared along phi that
    differ in their window are refused, naming both files."""
    a = replica_files(tmp_path, "quadruplet", 0.031, 0.0, replicas=2)
    other = tmp_path / "other"
    other.mkdir()
    b = replica_files(other, "quadruplet", 0.031, 0.0, replicas=1, seed0=5, stats=10.0)  # seed 6, a shorter window
    with pytest.raises(ValueError, match=r"replicas of one point.*time\.stats: 20\.0 against 10\.0") as err:
        tables.summary(a + b)
    assert a[0] in str(err.value) and b[0] in str(err.value)
    twice = replica_files(other, "quadruplet", 0.031, 0.0, replicas=1, seed0=0)  # seed 1 again
    with pytest.raises(ValueError, match="same seed 1") as err:
        tables.summary(a + twice)
    assert a[0] in str(err.value) and twice[0] in str(err.value)
    c = replica_files(other, "quadruplet", 0.062, 0.0, replicas=2, stats=10.0)
    df = tables.summary(a + c)
    with pytest.raises(ValueError, match=r"compared along phi.*time\.stats") as err:
        tables.trend_details(df)
    assert a[0] in str(err.value) and c[0] in str(err.value)


def test_drifting_case_is_named(tmp_path):
    ds = synth.dataset(seed=4)
    counts = ds.Fn_star_block_counts.values.copy()
    counts[10:, :] = np.roll(counts[10:, :], 20, axis=1)  # the second half shifted by +10
    ds["Fn_star_block_counts"] = (("block", "Fn_star_bin"), counts)
    ds["Fn_star_block_sum"] = ds.Fn_star_block_sum + np.where(np.arange(20) >= 10, 10.0 * ds.Fn_star_block_count, 0)
    path = tmp_path / "quadruplet_phi0.062_h0.nc"
    ds.to_netcdf(path)
    row = tables.case_row(str(path))
    assert row["stationary"].startswith("drifting: mean")


def test_trends_find_the_seed_in_a_world_built_to_hold_it(grid, tables_out):
    df = tables.summary(grid)
    det = tables.trend_details(df)
    body = det[det.kind == "body"]
    # every body comparison of the three width findings resolved in the seed's direction
    assert (body.verdict == "yes").all(), body[body.verdict != "yes"].to_string()
    assert not det.in_seed[det.comparison.str.contains("phi=0.093: h/H")].any()
    assert det.in_seed[det.comparison.str.contains("phi=0.062: h/H")].all()
    shape = det[det.kind == "shape"]
    assert len(shape) == 12 and (shape.verdict == "yes").mean() >= 0.5  # Laplace at h/H = 0.3
    assert set(det.verdict) <= {"yes", "no", "unresolved"}  # every point has its interval
    # the seed's exception: doublets at h/H = 0.3, compressive tails (4 rates, block maxima, p0.1)
    assert (det.note != "").sum() == 6
    tr = tables.trends(df, det)
    assert tr[tr.kind == "body"].verdict.tolist() == ["yes"] * 6
    # the peak level: the mean block maximum of |F_n*| with its interval against 20
    peaks = df.copy()
    for value, se, word in ((48.0, 2.0, "yes"), (12.0, 1.0, "no"), (21.0, 2.0, "unresolved"),
                            (48.0, np.nan, "untestable")):
        t = 4.302652729911275  # Student t, 2 degrees of freedom, 97.5 %
        peaks["blockmax_abs_mean"], peaks["blockmax_abs_mean_se"] = value, se
        peaks["blockmax_abs_mean_lo"], peaks["blockmax_abs_mean_hi"] = value - t * se, value + t * se
        verdict, numbers = tables.trend_peak_level(peaks)[1:]
        assert verdict == word and f"27 {word}" in numbers
    out = tables_out
    assert pd.read_csv(out["trends_csv"]).shape[0] == len(tr) == 1 + sum(len(m) for *_, m in tables.FINDINGS)
    assert pd.read_csv(out["trends_detail_csv"]).shape[0] == len(det)
    assert open(out["summary_md"]).read().count("\n") >= 29
    assert len(pd.read_csv(out["runs_csv"])) == 27 * R and len(pd.read_csv(out["summary_csv"])) == 27


def test_trends_turn_unresolved_when_the_noise_grows(tmp_path):
    """The same widths as the world above for quadruplets at phi 0.031 and 0.062, the scale of each
    block modulated at random: the body verdicts go from yes to mostly unresolved."""
    verdicts = {}
    for noise in (0.0, 1.0):
        d = tmp_path / f"noise{noise}"
        d.mkdir()
        paths = [p for i, phi in enumerate(PHIS) for p in replica_files(d, "quadruplet", phi, 0.0, seed0=10 * i,
                                                                        width=width_of("quadruplet", phi, 0.0),
                                                                        block_noise=noise)]
        det = tables.trend_details(tables.summary(paths))
        verdicts[noise] = det[det.kind == "body"].verdict.tolist()
    assert verdicts[0.0] == ["yes"] * 4
    assert verdicts[1.0].count("unresolved") >= 3, verdicts


def test_trends_say_no_where_the_finding_is_absent(grid):
    df = tables.summary(grid)
    flipped = df.copy()
    for c in ("Fn_std", "Fn_std_lo", "Fn_std_hi"):  # widths now shrink with phi
        flipped[c] = 100.0 - df[c]
    det = tables.trend_details(flipped)
    std_phi = det[(det.measure == "std") & det.finding.str.startswith("tails")]
    assert (std_phi.verdict == "no").all()
    assert tables.trends(df.iloc[:0]).verdict.iloc[0].startswith("not tested")


def test_breakage_rates():
    fp = np.array([[1.5, np.nan], [np.nan, np.nan]])  # threshold x agglomerate, window from t* 1 of length 4
    frac, rate = breakage.rates(fp, 1.0, 4.0)
    assert frac == pytest.approx([0.5, 0.0])
    assert rate == pytest.approx([1 / (0.5 + 4.0), 0.0])


def test_breakage_table_and_figure(grid, tmp_path):
    ranges = {"tensile": [10, 100], "compressive": [10, 100]}
    out = dict(csv=str(tmp_path / "b.csv"), md=str(tmp_path / "b.md"), pdf=str(tmp_path / "b.pdf"), png=str(tmp_path / "b.png"))
    breakage.main(grid, ranges, AXES, out)
    df = pd.read_csv(out["csv"])
    assert df.threshold.between(10, 100).all() and set(df["mode"]) == {"tensile", "compressive"}
    assert len(df) == 27 * R * 2 * 21  # 10**(k/20) for k = 20..40
    assert df.fraction_crossed.between(0, 1).all()
    # a larger threshold is crossed by no more agglomerates
    for _, g in df.groupby(["case", "mode"]):
        assert np.all(np.diff(g.sort_values("threshold").fraction_crossed.values) <= 0)
    assert open(out["png"], "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_figures_draw_every_panel_and_survive_absent_cases(grid, tmp_path):
    panels = dict(fig5_phi=[["quadruplet", p, 0.0] for p in (0.093, 0.062, 0.031)],
                  fig5_geometry=[["quadruplet", 0.062, h] for h in GEOMS],
                  fig5_shape=[[s, 0.062, 0.0] for s in SHAPES],
                  flow_uniform=["quadruplet", 0.093, 0.0],
                  flow_contracted=[["quadruplet", 0.062, 0.2], ["quadruplet", 0.062, 0.3]])
    figures.draw_all(grid, panels, AXES, str(tmp_path / "all"))
    some = [p for p in grid if "quadruplet" not in p]  # Figs. 2-4 and most of 5 without their cases
    figures.draw_all(some, panels, AXES, str(tmp_path / "some"))
    for sub in ("all", "some"):
        for n in (2, 3, 4, 5, 6):
            assert (tmp_path / sub / f"fig{n}.pdf").read_bytes()[:4] == b"%PDF"
            assert (tmp_path / sub / f"fig{n}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_results_doc_restates_the_tables(grid, tables_out, tmp_path):
    """docs/results-default.md from the tables: cost summed from the files, each finding with its
    verdicts as the trend table counts them, one summary row per case; the CSVs and figures copied."""
    import results_doc

    tab = tables_out
    brk = str(tmp_path / "breakage.csv")
    pd.DataFrame({"case": ["x"]}).to_csv(brk, index=False)
    fig = tmp_path / "fig6.png"
    fig.write_bytes(b"\x89PNG\r\n\x1a\n")
    inp = dict(runs=grid, summary=tab["summary_csv"], trends=tab["trends_csv"], trends_detail=tab["trends_detail_csv"],
               breakage=brk, figures=[str(fig)])
    out = dict(doc=str(tmp_path / "docs" / "results.md"), figures=[str(tmp_path / "fig6_copy.png")],
               **{f"{k}_csv": str(tmp_path / f"copy_{k}.csv") for k in ("summary", "trends", "trends_detail", "breakage")})
    results_doc.main(inp, out, {"root": str(tmp_path)})
    doc = open(out["doc"]).read()
    facts = results_doc.run_facts(grid)
    assert f"{facts.wall_time_s.sum():.0f} s of one-thread solver jobs for {27 * R} runs" in doc
    # the profile of the runs read, from their own resolved cases, with their seeds and commits
    assert "1.0/γ̇w of spin-up and 20.0/γ̇w of statistics per run" in doc
    assert "(3 replica(s) per point)" in doc and "3 replicas per point (Student t" in doc
    assert "Runs made by commit(s) " in doc
    tr = pd.read_csv(tab["trends_csv"])
    for r in tr.itertuples():
        assert r.all_cases in doc
    tables_part = doc.split("## Tables")[1]
    assert sum(line.startswith("| ") for line in tables_part.splitlines()) == 1 + 27
    # what the runs could see: one row per unresolved comparison with an interval, and the
    # replicas that would resolve it are the first count whose interval excludes zero
    det = pd.read_csv(tab["trends_detail_csv"])
    seen = det[np.isfinite(det.smallest_seen)]
    assert len(seen) > 0 and "## What the runs could see, and what would resolve the rest" in doc
    design = doc.split("## What the runs could see")[1].split("## Tables")[0]
    rows = [line for line in design.splitlines() if line.startswith("| ") and not line.startswith("| finding")]
    assert len(rows) == int((seen.verdict == "unresolved").sum())
    assert (seen.smallest_seen >= 0).all()
    un = seen[seen.verdict == "unresolved"]
    assert (un.smallest_seen >= un.difference.abs()).all()  # unresolved: the interval holds zero
    res = seen[seen.verdict.isin(["yes", "no"])]
    assert (res.smallest_seen < res.difference.abs()).all()
    for finding in seen.finding.unique():
        assert f"- {finding}: " in design
    # against the seed: one row per claim, the a = 3 verdicts per kind from the trend table, a = 6
    # not run (no resolution verdicts in this root) until a resolution table is given
    seed = doc.split("## Against the seed")[1].split("## ")[0]
    claim_rows = [line for line in seed.splitlines() if line.startswith("| ") and "the seed's claim" not in line]
    assert len(claim_rows) == len(results_doc.SEED_CLAIMS) and all(r.endswith("| not run |") for r in claim_rows)
    shape = tr[tr.finding == results_doc.SEED_CLAIMS[0][1]]
    assert results_doc._by_kind(shape, "verdict") in claim_rows[0]
    res = det.rename(columns={"verdict": "verdict_a6"})
    res.loc[res.finding == results_doc.SEED_CLAIMS[2][1], "verdict_a6"] = "yes"
    text = results_doc.document(facts, pd.read_csv(tab["summary_csv"]), tr, "abc", "today", det, res)
    rows6 = [line for line in text.split("## Against the seed")[1].split("## ")[0].splitlines()
             if line.startswith("| ") and "the seed's claim" not in line]
    assert rows6[2].endswith("| tail: yes; body: yes |")
    assert rows6[1].endswith("| not in the check |")  # the peak level is not a comparison of points
    # a run with an overlay names it in the title and in the command that made the report
    over = results_doc.document(facts, pd.read_csv(tab["summary_csv"]), tr, "abc", "today", det, None,
                                ["config/config.yaml", "config/phi0.062.yaml"])
    assert over.startswith("# The default study with `config/phi0.062.yaml` (today)")
    assert "`snakemake --cores 2 results_doc --configfile config/phi0.062.yaml`" in over
    assert doc.startswith("# The default study (") and "`snakemake --cores 2` with `config/config.yaml`;" in doc
    assert pd.read_csv(out["summary_csv"]).shape == pd.read_csv(tab["summary_csv"]).shape
    assert open(out["figures"][0], "rb").read() == fig.read_bytes()
    # runs of different resolved settings are not reported as one study
    odd = str(synth.write(tmp_path / "odd.nc", agglomerate="doublet", spinup=2.0, seed=99))
    with pytest.raises(ValueError, match=r"runs of one study.*time\.spinup: 1\.0 against 2\.0") as err:
        results_doc.run_facts(grid[:2] + [odd])
    assert grid[0] in str(err.value) and odd in str(err.value)
