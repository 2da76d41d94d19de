"""The speed-against-error study: the runs a config expands to, the report built from synthetic
records (errors against other runs, table, figures, the profiles' section), one problem through
``python -m solver validate`` read back, and bad knobs refused before any compute."""
import json
import os
import sys

import numpy as np
import pandas as pd
import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
import speed_vs_error  # noqa: E402
import sve  # noqa: E402


def test_runs_vary_one_knob_at_a_time_from_the_base():
    section = {"variant": "quick", "variants": {"quick": {
        "duct": {"base": {"a": 3}, "vary": {"a": [3, 4, 6], "precision": ["float32"]}},
        "approach": {"base": {"a": 3, "prefactor": "classical"}, "vary": {"prefactor": ["none", "seed"]}}}}}
    r = sve.runs(section, "quick")
    assert r == {("duct", "base"): {"a": 3}, ("duct", "a-4"): {"a": 4}, ("duct", "a-6"): {"a": 6},
                 ("duct", "precision-float32"): {"a": 3, "precision": "float32"},
                 ("approach", "base"): {"a": 3, "prefactor": "classical"},
                 ("approach", "prefactor-none"): {"a": 3, "prefactor": "none"},
                 ("approach", "prefactor-seed"): {"a": 3, "prefactor": "seed"}}
    assert sve.cli_args({"a": 4, "precision": "float32"}) == '--set a=4 --set precision="float32"'
    with pytest.raises(ValueError, match="variant = 'huge' is outside the allowed set: quick"):
        sve.runs(section, "huge")


def test_shipped_config_expands_and_every_knob_is_known():
    from solver.validation import runner

    with open(os.path.join(ROOT, "config", "speed_vs_error.yaml")) as fh:
        section = yaml.safe_load(fh)
    for variant in ("quick", "full"):
        runs = sve.runs(section, variant)
        assert {p for p, _ in runs} == set(runner.PROBLEMS)
        for (problem, _), knobs in runs.items():
            runner.knobs_for(problem, knobs)  # raises on an unknown knob


def _record(problem, tag, quantity, measured, reference, error, wall, **knobs):
    return dict(problem=problem, quantity=quantity, measured=measured, reference=reference, error=error,
                wall_s=wall, mlups=1.0, peak_rss_mb=100.0, **{f"knob_{k}": v for k, v in knobs.items()}), tag


def test_report_from_records(tmp_path):
    recs = [
        _record("ridge", "base", "flow rate / empty duct", 0.90, np.nan, np.nan, 10.0, a=2.0, precision="float64"),
        _record("ridge", "a-3", "flow rate / empty duct", 0.88, np.nan, np.nan, 40.0, a=3.0, precision="float64"),
        _record("ridge", "a-4", "flow rate / empty duct", 0.87, np.nan, np.nan, 90.0, a=4.0, precision="float64"),
        _record("multiphase", "base", "std", 8.0, np.nan, np.nan, 100.0, a=3.0, n_iter=3),
        _record("multiphase", "base", "p99", 20.0, np.nan, np.nan, 100.0, a=3.0, n_iter=3),
        _record("multiphase", "n_iter-1", "std", 8.4, np.nan, np.nan, 80.0, a=3.0, n_iter=1),
        _record("multiphase", "n_iter-1", "p99", 19.2, np.nan, np.nan, 80.0, a=3.0, n_iter=1),
        _record("sc_drag", "base", "drag K / K_SC", 1.001, 1.0, 0.001, 5.0, a=3.0, n_iter=3),
        _record("sc_drag", "n_iter-1", "drag K / K_SC", 0.998, 1.0, -0.002, 4.0, a=3.0, n_iter=1),
    ]
    paths = []
    for rec, tag in recs:
        d = tmp_path / "runs" / rec["problem"]
        d.mkdir(parents=True, exist_ok=True)
        p = d / f"{tag}.json"
        old = json.loads(p.read_text()) if p.exists() else []
        p.write_text(json.dumps(old + [rec]))
        if str(p) not in paths:
            paths.append(str(p))
    prof = tmp_path / "profile.yaml"
    prof.write_text(yaml.safe_dump({"profile": {"resolution": {"a": 3, "steps_per_shear_time": 660},
                                                "ibm": {"n_iter": 1}}}))
    figs = [str(tmp_path / "fig" / f"{p}.png") for p in ("multiphase", "ridge", "sc_drag")]
    speed_vs_error.main(paths, str(tmp_path / "table.csv"), str(tmp_path / "doc.md"), figs, "quick",
                        {"default": str(prof)})
    t = pd.read_csv(tmp_path / "table.csv")
    rid = t[t.problem == "ridge"].set_index("run")
    assert rid.loc["base", "error"] == pytest.approx(0.90 / 0.87 - 1)  # against the finest (a = 4)
    assert np.isnan(rid.loc["a-4", "error"])
    mp = t[(t.problem == "multiphase") & (t.run == "n_iter-1")].set_index("quantity")
    assert mp.loc["std", "error"] == pytest.approx(0.4 / 8.0)  # in units of the base's std
    assert mp.loc["p99", "error"] == pytest.approx(-0.8 / 8.0)
    assert all(os.path.getsize(f) > 1000 for f in figs)
    doc = (tmp_path / "doc.md").read_text()
    assert "n_iter = 1: wall time 0.80 x the base's" in doc  # the profile's n_iter against the multiphase base
    assert "sc_drag, n_iter = 1: wall time 0.80 x the base's; drag K / K_SC: -0.20% (base +0.10%)" in doc


def test_validate_cli_runs_a_problem_and_writes_records(tmp_path, cli):
    out = tmp_path / "duct.json"
    r = cli("validate", "duct", "--set", "a=1", "--threads", "1", "--json", out, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (rec,) = json.loads(out.read_text())
    assert rec["problem"] == "duct" and rec["knob_a"] == 1 and rec["wall_s"] > 0 and rec["peak_rss_mb"] > 0
    assert 0 < rec["error"] < 0.01  # H = 20 nodes: second-order error well below 1%
    assert rec["mlups"] > 0


@pytest.mark.parametrize("args,words", [
    (("validate", "tunnel"), ["problem = 'tunnel'", "duct | ridge"]),
    (("validate", "duct", "--set", "n_iter=2"), ["knob 'n_iter'", "a | precision"]),
    (("validate", "sc_drag", "--set", "precision=float16"), ["precision = 'float16'", "float32 | float64"]),
    (("validate", "sc_drag", "--set", "a=0.5"), ["a = 0.5", ">= 1"]),
])
def test_bad_knobs_are_refused_before_any_compute(tmp_path, cli, args, words):
    r = cli(*args, "--json", tmp_path / "x.json", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("error: ")
    for w in words:
        assert w in r.stderr, r.stderr
    assert not (tmp_path / "x.json").exists()


def test_target_end_to_end_on_tiny_problems(tmp_path):
    """``snakemake speed_vs_error`` with a tiny configuration: every run is a job, and the report
    writes the table, one figure per problem and the Markdown page."""
    from tests.workflow.test_workflow import smoke_config, snakemake

    sve_file = tmp_path / "sve.yaml"
    sve_file.write_text(yaml.safe_dump({"variant": "quick", "variants": {
        "quick": {"duct": {"base": {"a": 1}, "vary": {"a": [1.5], "precision": ["float32"]}},
                  "ridge": {"base": {"a": 1}, "vary": {"a": [1.25]}}},
        "full": {}}}))
    config = dict(smoke_config(), speed_vs_error_file=str(sve_file))
    r = snakemake(tmp_path, config, "--cores", "2", "speed_vs_error")
    assert r.returncode == 0, r.stderr[-3000:]
    t = pd.read_csv(tmp_path / "results" / "speed_vs_error" / "table.csv")
    assert t.equals(pd.read_csv(tmp_path / "docs" / "data" / "speed-vs-error.csv"))
    assert sorted(set(t["run"])) == ["a-1.25", "a-1.5", "base", "precision-float32"]
    assert t[t.problem == "duct"]["error"].between(0, 0.05).all()
    for p in ("duct", "ridge"):
        assert (tmp_path / "docs" / "figures" / "speed-vs-error" / f"{p}.png").stat().st_size > 1000
    doc = (tmp_path / "docs" / "speed-vs-error.md").read_text()
    assert "## Square duct against the series" in doc and "### default" in doc
