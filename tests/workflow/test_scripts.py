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


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    paths = []
    for i, (shape, phi, h) in enumerate(study.study_points(AXES)):
        tail = "exponential" if (h == 0.3 and shape != "doublet") else "gaussian"
        paths.append(str(synth.write(d / f"{study.case_id(shape, phi, h)}.nc", agglomerate=shape, phi=phi,
                                     h_over_H=h, width=width_of(shape, phi, h), tail=tail, seed=i)))
    return paths


@pytest.fixture(scope="module")
def tables_out(grid, tmp_path_factory):
    """The files of ``tables.main`` on the synthetic study."""
    d = tmp_path_factory.mktemp("tables")
    out = {k: str(d / f"{k}.{k.split('_')[-1]}") for k in ("summary_csv", "summary_md", "trends_csv", "trends_md",
                                                            "trends_detail_csv")}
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
    df = tables.summary(grid)
    assert len(df) == 27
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
    lap = df[df.case == "quadruplet_phi0.093_h0.3"].iloc[0]
    assert lap.tail_shape_tensile_lo < 1.0 < lap.tail_shape_tensile_hi  # an exponential tail
    assert row.tail_shape_tensile_hi < 1.0  # a Gaussian one
    assert (df.stationary == "yes").mean() > 0.8  # stationary by construction (family-wise 5 % false alarms)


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
    assert set(det.verdict) <= {"yes", "no", "unresolved"}
    assert (det.note != "").sum() == 5  # the seed's exception: doublets at h/H = 0.3, compressive tails
    tr = tables.trends(df, det)
    assert tr[tr.kind == "body"].verdict.tolist() == ["yes"] * 6
    peaks = df.copy()
    peaks["Fn_max"], peaks["Fn_min"] = 48.0, -30.0
    assert tables.trend_peak_level(peaks)[1] == "yes"
    peaks["Fn_max"], peaks["Fn_min"] = 12.0, -9.0
    assert tables.trend_peak_level(peaks)[1] == "no"
    out = tables_out
    assert pd.read_csv(out["trends_csv"]).shape[0] == len(tr) == 1 + sum(len(m) for _, _, m in tables.FINDINGS)
    assert pd.read_csv(out["trends_detail_csv"]).shape[0] == len(det)
    assert open(out["summary_md"]).read().count("\n") >= 29


def test_trends_turn_unresolved_when_the_noise_grows(tmp_path):
    """The same widths as the world above for quadruplets at phi 0.031 and 0.062, the scale of each
    block modulated at random: the body verdicts go from yes to mostly unresolved."""
    verdicts = {}
    for noise in (0.0, 1.0):
        paths = [str(synth.write(tmp_path / f"{study.case_id('quadruplet', phi, 0.0)}_{noise}.nc", agglomerate="quadruplet",
                                 phi=phi, width=width_of("quadruplet", phi, 0.0), seed=i, block_noise=noise))
                 for i, phi in enumerate(PHIS)]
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
    assert len(df) == 27 * 2 * 21  # 10**(k/20) for k = 20..40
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
    profile = {"resolution": {"a": 3, "steps_per_shear_time": 500}, "time": {"spinup": 10, "stats": 40}, "mach_cap": 0.15}
    results_doc.main(inp, out, {"profile": profile, "root": str(tmp_path)})
    doc = open(out["doc"]).read()
    facts = results_doc.run_facts(grid)
    assert f"{facts.wall_time_s.sum():.0f} s of one-thread solver jobs for 27 cases" in doc
    tr = pd.read_csv(tab["trends_csv"])
    for r in tr.itertuples():
        assert r.all_cases in doc
    assert sum(line.startswith("| ") for line in doc.splitlines()) == 1 + 27
    assert pd.read_csv(out["summary_csv"]).shape == pd.read_csv(tab["summary_csv"]).shape
    assert open(out["figures"][0], "rb").read() == fig.read_bytes()
