"""The A/B scripts. scripts/bench_ab.py: each checkout's bench_coupling.py runs in its own
process, the rounds alternate which goes first, and the summary is the median and range of each
side and of the per-round ratio B / A (fake checkouts whose benchmark writes known numbers).
scripts/bench_cases.py: its cases are the workflow's resolved cases of the study points."""
import importlib.util
import json
import os
import textwrap

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _load(name="bench_ab"):
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, "scripts", f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake_checkout(path, scale, log):
    """A directory with a scripts/bench_coupling.py that logs its call and writes median_ms =
    scale * (1, 2, 3, 4, 5) plus the call's index (so that the rounds differ)."""
    os.makedirs(path / "scripts")
    (path / "scripts" / "bench_coupling.py").write_text(textwrap.dedent(f"""
        import json, sys
        out = sys.argv[sys.argv.index("--json") + 1]
        with open({str(log)!r}, "a") as fh:
            fh.write({str(path.name)!r} + " " + " ".join(sys.argv[1:-2]) + "\\n")
        n = sum(1 for _ in open({str(log)!r}))
        keys = ("fluid", "ibm", "rest", "coupled", "fluid_forced")
        json.dump({{"median_ms": {{k: {scale} * (i + 1) + n for i, k in enumerate(keys)}}}}, open(out, "w"))
    """))


def test_rounds_alternate_and_ratios_are_per_round(tmp_path):
    log = tmp_path / "calls.log"
    _fake_checkout(tmp_path / "base", 10.0, log)
    _fake_checkout(tmp_path / "new", 5.0, log)
    out = tmp_path / "ab.json"
    summary = _load().main(["--a-dir", str(tmp_path / "base"), "--b-dir", str(tmp_path / "new"), "--rounds", "3",
                            "--json", str(out), "--", "--a", "3", "--threads", "2"])
    calls = log.read_text().split("\n")[:-1]
    assert [c.split()[0] for c in calls] == ["base", "new", "new", "base", "base", "new"]
    assert all(c.split()[1:] == ["--a", "3", "--threads", "2"] for c in calls)
    # call n (1-based) adds n: coupled (the fourth key) of A is 40 + n, of B 20 + n
    a = [40 + 1, 40 + 4, 40 + 5]  # calls 1, 4, 5
    b = [20 + 2, 20 + 3, 20 + 6]  # calls 2, 3, 6
    q = sorted(y / x for x, y in zip(a, b))
    assert summary["coupled"]["A"] == (44, 41, 45)
    assert summary["coupled"]["B"] == (23, 22, 26)
    assert summary["coupled"]["ratio"] == pytest.approx((q[1], q[0], q[2]))
    saved = json.loads(out.read_text())
    assert [r["order"] for r in saved["rounds"]] == ["AB", "BA", "AB"]


def test_one_sides_options_reach_that_side_only(tmp_path):
    log = tmp_path / "calls.log"
    _fake_checkout(tmp_path / "same", 1.0, log)
    _load().main(["--a-dir", str(tmp_path / "same"), "--b-dir", str(tmp_path / "same"), "--rounds", "2",
                  "--b-args", "--inner rigid", "--", "--a", "3"])
    calls = [c.split()[1:] for c in log.read_text().split("\n")[:-1]]
    # rounds AB, BA: the second and third calls are B's
    assert calls == [["--a", "3"], ["--a", "3", "--inner", "rigid"], ["--a", "3", "--inner", "rigid"], ["--a", "3"]]


def test_a_directory_without_the_benchmark_is_refused(tmp_path):
    with pytest.raises(SystemExit):
        _load().main(["--a-dir", str(tmp_path), "--b-dir", str(tmp_path), "--", "--a", "3"])


def test_zero_rounds_are_refused(tmp_path):
    _fake_checkout(tmp_path / "x", 1.0, tmp_path / "log")
    with pytest.raises(SystemExit):
        _load().main(["--a-dir", str(tmp_path / "x"), "--b-dir", str(tmp_path / "x"), "--rounds", "0"])


def test_bench_cases_runs_the_workflows_resolved_cases(tmp_path):
    import sys

    import yaml

    mod = _load("bench_cases")
    assert mod.parse_point("triplet, 0.031, 0.3") == ("triplet", 0.031, 0.3)
    with pytest.raises(Exception, match="agglomerate,phi,h_over_H"):
        mod.parse_point("triplet 0.031")
    files = mod.case_files([("doublet", 0.062, 0.2)], str(tmp_path))
    sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
    import study
    from solver.case import settings

    with open(os.path.join(ROOT, "config", "config.yaml")) as fh:
        config = yaml.safe_load(fh)
    raw, _ = study.point_case(config, ("doublet", 0.062, 0.2))
    assert open(files["doublet_phi0.062_h0.2"]).read() == study.case_text(settings.from_case(raw).case)


def test_bench_coupling_builds_the_case_with_the_inner_fluid_asked_for():
    """``--inner rigid`` reaches the case (``ibm.inner``) and so the IBM that is timed."""
    import argparse
    bench_coupling = _load("bench_coupling")
    ns = argparse.Namespace(a=3.0, steps_per_shear_time=500, mach=None, kind="doublet", phi=0.031,
                            precision="float32", seed=1, n_iter=1, inner="rigid")
    cr = bench_coupling.build(ns)
    assert cr.settings.ibm.inner == "rigid" and cr.susp.ibm.inner == "rigid"
