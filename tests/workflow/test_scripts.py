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
    assert row.contacts == 18 and row.n_agglomerates == 3 and row.status == "complete"
    assert row.samples == row.contacts * row.stats_steps
    assert row.Fn_mean == pytest.approx(1.0, abs=0.5)
    assert row.Fn_std == pytest.approx(width_of("quadruplet", 0.062, 0.0), rel=0.1)
    assert row.Fn_min <= row.Fn_p01 <= row.Fn_p50 <= row.Fn_p99 <= row.Fn_max
    assert row.collisions_per_agglomerate_per_shear_time == pytest.approx(7 / 3 / 4.0)
    assert df[df.case == "quadruplet_phi0.093_h0.3"].iloc[0].tensile_tail == "exponential"


def test_trends_find_the_seed_in_a_world_built_to_hold_it(grid, tmp_path):
    df = tables.summary(grid)
    tr = tables.trends(df)
    verdict = dict(zip(tr.finding, tr.reproduced))
    assert list(verdict.values())[:3] == ["yes", "yes", "yes"], tr.to_string()
    assert tr.reproduced.iloc[3] in ("yes", "partly")
    peaks = df.copy()
    peaks["Fn_max"], peaks["Fn_min"] = 48.0, -30.0
    assert tables.trend_peak_level(peaks)[1] == "yes"
    peaks["Fn_max"], peaks["Fn_min"] = 12.0, -9.0
    assert tables.trend_peak_level(peaks)[1] == "no"
    out = {k: str(tmp_path / f"{k}.{k.split('_')[1]}") for k in ("summary_csv", "summary_md", "trends_csv", "trends_md")}
    tables.main(grid, out)
    assert pd.read_csv(out["trends_csv"]).shape[0] == 5
    assert open(out["summary_md"]).read().count("\n") >= 29


def test_trends_say_no_where_the_finding_is_absent(grid):
    df = tables.summary(grid)
    flipped = df.copy()
    flipped["Fn_p99"] = df.Fn_p99.max() - df.Fn_p99 + 1  # widths now shrink with phi
    flipped["Fn_p01"] = 0.0
    tr = tables.trends(flipped)
    assert tr.reproduced.iloc[0] == "no"
    assert tables.trends(df.iloc[:0]).reproduced.iloc[0].startswith("not tested")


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
