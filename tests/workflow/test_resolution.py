"""The resolution check (target ``resolution``): its cases (every point at every radius, the Mach
number of a = 3) and its report on synthetic files whose contraction effect is there at a = 3 and
gone at a = 6."""
import os
import sys

import pandas as pd
import yaml

from solver.case import settings
from tests.workflow import synth

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
import resolution  # noqa: E402
import study  # noqa: E402

with open(os.path.join(ROOT, "config", "resolution.yaml")) as fh:
    CONFIG = yaml.safe_load(fh)


def test_the_points_of_each_radius_with_replicas_and_the_mach_number_of_a3():
    cases = study.resolution_cases(CONFIG)
    per = study.resolution_points(CONFIG)
    R = CONFIG["replicas"]
    assert R >= 2 and len(cases) == R * sum(len(p) for p in per.values())
    assert len(per[3]) == len(CONFIG["points"]) and len(per[6]) == 2  # a = 6: the doublets' pair only
    assert {"res_a3_quadruplet_phi0.062_h0", "res_a6_doublet_phi0.031_h0.3_r3", "res_a6_doublet_phi0.031_h0"} <= set(cases)
    assert "res_a6_quadruplet_phi0.062_h0" not in cases
    machs = set()
    for name, (raw, threads) in cases.items():
        s = settings.from_case(raw)  # valid, calibrated radius included
        assert s.time.spinup == CONFIG["profile"]["time"]["spinup"] and s.time.stats == CONFIG["profile"]["time"]["stats"]
        machs.add(round(s.units.mach_expected, 3))
        assert s.sampling.snapshots == (s.time.spinup + s.time.stats,) and threads == CONFIG["threads"]
    assert len(machs) == 1  # the same Mach number at every radius
    raw6 = cases["res_a6_doublet_phi0.031_h0"][0]
    assert raw6["resolution"] == {"a": 6, "steps_per_shear_time": 1000}
    seeds = [cases[study.replica_name("res_a6_doublet_phi0.031_h0", k)][0]["seed"] for k in range(1, R + 1)]
    assert seeds == [CONFIG["profile"]["seed"] + k for k in range(R)]


def test_bad_only_at_is_refused_naming_it():
    import pytest

    for only, words in (({5: [["doublet", 0.031, 0.0]]}, ["only_at.5", "radii"]),
                        ({6: [["triplet", 0.031, 0.0]]}, ["only_at.6", "triplet"])):
        with pytest.raises(ValueError) as err:
            study.resolution_cases({**CONFIG, "only_at": only})
        for w in words:
            assert w in str(err.value)


def test_a3_cases_that_are_study_runs_read_them(tmp_path):
    """The resolution check at a = 3 with the study's profile and seeds reads the study's runs
    (``RESOLUTION_RUNS`` of common.smk: the same resolved case text) instead of running them again."""
    from solver.case import settings as sm

    with open(os.path.join(ROOT, "config", "config.yaml")) as fh:
        cfg = yaml.safe_load(fh)
    st = study.study_cases(cfg)
    res = study.resolution_cases(CONFIG)
    text = {n: study.case_text(sm.from_case(raw).case) for n, (raw, _) in {**st, **res}.items()}
    by_text = {text[n]: n for n in st}
    same = {n: by_text[text[n]] for n in res if text[n] in by_text}
    assert same["res_a3_doublet_phi0.031_h0"] == "doublet_phi0.031_h0"
    assert same["res_a3_quadruplet_phi0.062_h0_r3"] == "quadruplet_phi0.062_h0_r3"
    # every a = 3 case that the study also runs (same point, same replica) is read, each from its own
    # run; the replicas the study does not run (doublets phi = 0.031 have one there) run here
    a3 = [n for n in res if n.startswith("res_a3_")]
    assert {n for n in a3 if n.removeprefix("res_a3_") in st} == set(same)
    assert all(same[n] == n.removeprefix("res_a3_") for n in same)
    assert "res_a3_doublet_phi0.031_h0.3_r3" in a3 and "res_a3_doublet_phi0.031_h0.3_r3" not in same
    assert not any(n.startswith(("res_a4", "res_a6")) for n in same)


def test_the_report_says_where_a_verdict_changes_between_radii(tmp_path):
    paths = []
    for a, widened in ((3, 9.0), (6, 5.0)):  # the contraction widens the PDFs at a = 3 only
        for k, (agg, phi) in enumerate((("quadruplet", 0.062), ("doublet", 0.031))):
            for h in (0.0, 0.3):
                for r in (1, 2, 3):  # three replicas of each point at each radius
                    ds = synth.dataset(agglomerate=agg, phi=phi, h_over_H=h, width=5.0 if h == 0 else widened,
                                       seed=100 * a + 10 * k + r, stats=20.0)  # the same draws at both h
                    ds.attrs["a"] = float(a)
                    case = yaml.safe_load(ds.attrs["case_yaml"])
                    case["resolution"] = {"a": a, "steps_per_shear_time": 500 * a // 3}
                    ds.attrs["case_yaml"] = yaml.safe_dump(case)
                    p = tmp_path / f"{study.replica_name(f'res_a{a}_{study.case_id(agg, phi, h)}', r)}.nc"
                    ds.to_netcdf(p)
                    paths.append(str(p))
    out = {"doc": str(tmp_path / "resolution.md"), "csv": str(tmp_path / "r.csv"),
           "verdicts_csv": str(tmp_path / "v.csv"), "pdfs": str(tmp_path / "f" / "pdfs.png"),
           "statistics": str(tmp_path / "f" / "statistics.png")}
    resolution.main(paths, out, CONFIG)
    det = pd.read_csv(out["verdicts_csv"])
    for shape in ("quadruplet", "doublet"):
        std = det[(det.measure == "std") & det.comparison.str.startswith(shape)].iloc[0]
        assert std.verdict_a3 == "yes" and std.verdict_a6 == "unresolved" and bool(std.changes)
    df = pd.read_csv(out["csv"])
    assert sorted(df.a.unique()) == [3.0, 6.0] and len(df) == 8 and (df.replicas == 3).all()
    doc = open(out["doc"]).read()
    assert "change verdict between a = 3 and a = 6" in doc and "![PDFs at every radius]" in doc
    for f in ("pdfs", "statistics"):
        assert open(out[f], "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_the_window_that_would_resolve_a_comparison(tmp_path, capsys):
    """``scripts/window_needed.py``: a difference known only to within +-w over a window T is
    resolved from about T (w / |d|)^2 on; for a contraction effect that is there, the window
    needed is shorter than the one run."""
    sys.path.insert(0, os.path.join(ROOT, "scripts"))
    import window_needed

    paths = []
    for h, width in ((0.0, 5.0), (0.3, 6.0)):
        p = tmp_path / f"{study.case_id('quadruplet', 0.062, h)}.nc"
        synth.dataset(agglomerate="quadruplet", phi=0.062, h_over_H=h, width=width, seed=3, stats=20.0).to_netcdf(p)
        paths.append(str(p))
    window_needed.main(paths)
    out = capsys.readouterr().out
    line = next(row for row in out.splitlines() if "| std |" in row)
    needed = float(line.strip("|").split("|")[-1])
    assert 0 < needed < 20.0 and "| yes |" in line
