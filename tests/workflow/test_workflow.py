"""The Snakemake workflow: the study DAG (dry runs in a scratch directory), validation before any
job, and (with the solver's warmup / --stop-after-steps / contract output) the smoke workflow end
to end and the resume of a run stopped part way."""
import copy
import os
import re
import shutil
import subprocess
import sys

import pytest
import xarray as xr
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "workflow", "scripts"))
import study  # noqa: E402


def snakemake(workdir, config, *args, timeout=600):
    path = os.path.join(workdir, "config.yaml")
    with open(path, "w") as fh:
        yaml.safe_dump(config, fh)
    cmd = [sys.executable, "-m", "snakemake", "-s", os.path.join(ROOT, "Snakefile"), "--directory", str(workdir),
           "--configfile", path, *args]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p))
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def default_config():
    with open(os.path.join(ROOT, "config", "config.yaml")) as fh:
        return yaml.safe_load(fh)


def smoke_config():
    with open(os.path.join(ROOT, "config", "smoke.yaml")) as fh:
        return yaml.safe_load(fh)


def scheduled(stdout, rule="run_case"):
    """Case names (None for rules without wildcards) of the jobs of ``rule`` in a dry run's output."""
    names, current = [], None
    for line in stdout.splitlines():
        m = re.match(r"^(?:local)?rule (\w+):", line)
        if m:
            current = m.group(1)
            if current == rule:
                names.append(None)
        m = re.match(r"^\s+wildcards: name=(\S+)", line)
        if m and current == rule:
            names[-1] = m.group(1)
    return names


def fake_results(workdir, names):
    """Existing results of ``names``: case files, the warm-up marker, then (newer) the netCDF."""
    runs = os.path.join(workdir, "results", "runs")
    os.makedirs(runs, exist_ok=True)
    stamp = 1_700_000_000
    for i, paths in enumerate(([f"{runs}/{n}.yaml" for n in names], [f"{workdir}/results/.kernels_compiled"],
                               [f"{runs}/{n}.nc" for n in names])):
        for p in paths:
            open(p, "a").close()
            os.utime(p, (stamp + 100 * i, stamp + 100 * i))


def test_default_study_runs_more_replicas_where_the_seed_makes_its_claims(tmp_path):
    config = default_config()
    assert config["replicas"] == 1
    more = study.replicas_at(config)
    assert set(more.values()) == {3} and len(more) == 4
    assert ("doublet", 0.062, 0.3) in more and ("quadruplet", 0.062, 0.0) in more
    r = snakemake(tmp_path, config, "-n", "--cores", "2")
    assert r.returncode == 0, r.stdout + r.stderr
    names = scheduled(r.stdout)
    assert len(names) == 27 + 2 * 4 and len(set(names)) == 35
    assert {"doublet_phi0.062_h0.3", "doublet_phi0.062_h0.3_r2", "doublet_phi0.062_h0.3_r3"} <= set(names)
    assert "quadruplet_phi0.062_h0.2" in names and "quadruplet_phi0.062_h0.2_r2" not in names
    assert "triplet_phi0.062_h0_r3" in names and "triplet_phi0.031_h0.3_r2" not in names
    assert len(scheduled(r.stdout, "warmup")) == 1
    assert not (tmp_path / "results").exists()
    # the replicas of a point: independent jobs with distinct seeds, the profile's first
    cases = study.study_cases(config)
    assert sorted(cases) == sorted(names)
    for point in study.study_points(config["study"]):
        name = study.case_id(*point)
        R = more.get((point[0], float(point[1]), float(point[2])), 1)
        seeds = [cases[study.replica_name(name, k)][0]["seed"] for k in range(1, R + 1)]
        assert seeds == [config["profile"]["seed"] + k for k in range(R)]
    assert study.interval_replicas(config) == 3


def test_replicas_at_sets_the_count_of_its_points_only():
    config = default_config()
    config["replicas"] = 2
    config["replicas_at"] = [{"replicas": 1, "points": [["triplet", 0.093, 0.3]]},
                             {"replicas": 4, "points": [["doublet", "0.031", 0]]}]
    cases = study.study_cases(config)
    assert "triplet_phi0.093_h0.3" in cases and "triplet_phi0.093_h0.3_r2" not in cases
    assert [k for k in cases if k.startswith("doublet_phi0.031_h0_") or k == "doublet_phi0.031_h0"] == [
        "doublet_phi0.031_h0", "doublet_phi0.031_h0_r2", "doublet_phi0.031_h0_r3", "doublet_phi0.031_h0_r4"]
    assert len(cases) == 2 * 25 + 1 + 4
    assert study.interval_replicas(config) == 2
    config["replicas"] = 1
    config["replicas_at"] = []
    assert study.interval_replicas(config) is None


@pytest.mark.parametrize("blocks, words", [
    ([{"replicas": 3, "points": [["doublet", 0.05, 0.0]]}], ["replicas_at[0].points", "[doublet, 0.05, 0.0]".replace(
        "[doublet", "['doublet'")]),
    ([{"replicas": 3, "points": [["doublet", 0.031, 0.0]]}, {"replicas": 2, "points": [["doublet", 0.031, 0.0]]}],
     ["replicas_at[1].points", "named twice"]),
    ([{"replicas": 0, "points": [["doublet", 0.031, 0.0]]}], ["replicas_at[0].replicas", "0"]),
])
def test_bad_replicas_at_is_refused_naming_the_block(blocks, words):
    config = default_config()
    config["replicas_at"] = blocks
    with pytest.raises(ValueError) as err:
        study.study_cases(config)
    for w in words:
        assert w in str(err.value), str(err.value)


@pytest.mark.parametrize("triggers", [[], ["--rerun-triggers", "mtime"]])
def test_a_new_axis_value_schedules_exactly_its_jobs(tmp_path, triggers):
    config = default_config()
    old = list(study.study_cases(config))
    fake_results(tmp_path, old)
    r = snakemake(tmp_path, config, "-n", "--cores", "2", *triggers)
    assert r.returncode == 0, r.stdout + r.stderr
    assert scheduled(r.stdout) == []  # everything is there
    config["study"]["phi"].append(0.124)
    r = snakemake(tmp_path, config, "-n", "--cores", "2", *triggers)
    assert r.returncode == 0, r.stdout + r.stderr
    new = sorted(set(study.study_cases(config)) - set(old))
    assert len(new) == 9 * config["replicas"] and sorted(scheduled(r.stdout)) == new


def test_overrides_are_deep_merged_per_axis_value():
    config = default_config()
    config["replicas"] = 1  # a seed per axis value: one replica only
    config["replicas_at"] = []
    config["overrides"] = {"phi": {0.031: {"time": {"stats": 60}, "threads": 4}}, "h_over_H": {"0.3": {"seed": 7}}}
    cases = study.study_cases(config)
    low = cases["doublet_phi0.031_h0"]
    assert low[0]["time"] == {"spinup": 10, "stats": 60} and low[1] == 4
    assert low[0]["sampling"]["snapshots"] == [70.0]  # end of the (longer) run
    other, threads = cases["doublet_phi0.062_h0.3"]
    assert other["time"]["stats"] == 40 and other["seed"] == 7 and threads == config["threads"]
    assert other["resolution"] == config["profile"]["resolution"]  # untouched by the overrides


def _bad(tmp_path, edit):
    config = default_config()
    edit(config)
    return snakemake(tmp_path, config, "-n", "--cores", "1")


@pytest.mark.parametrize("edit, words", [
    (lambda c: c["study"].update(ph=c["study"].pop("phi")), ["ph"]),
    (lambda c: c["study"].update(phi=[0.062, -1]) or c.update(replicas_at=[]), ["phi", "-1", "doublet_phi-1_h0"]),
    (lambda c: c["study"].update(phi=[0.031]), ["replicas_at[0].points", "0.062", "sets its own replicas_at"]),
    (lambda c: c["study"].update(agglomerate=["doublet", "pentuplet"]), ["agglomerate", "pentuplet"]),
    (lambda c: c["profile"].update(tme={"stats": 3}), ["tme"]),
    (lambda c: c.update(breakage={"tensile": [10, 100], "compresive": [1, 2]}), ["compresive"]),
    (lambda c: c.update(replicas=0), ["replicas", "0"]),
    (lambda c: c.update(replicas=-2), ["replicas", "-2"]),
    (lambda c: c.update(replicas=2.5), ["replicas", "2.5"]),
    (lambda c: c.update(overrides={"h_over_H": {0.3: {"seed": 7}}}), ["overrides.h_over_H.0.3.seed", "replicas = 3"]),
    (lambda c: c.update(replicas_at=[{"replicas": 2, "points": [["doublet", 0.031]]}]), ["replicas_at"]),
    (lambda c: c.update(replicas_at=[{"replicas": 2, "points": [["doublet", 0.05, 0.0]]}]),
     ["replicas_at[0].points", "0.05"]),
])
def test_a_bad_config_stops_before_any_job_naming_the_key(tmp_path, edit, words):
    r = _bad(tmp_path, edit)
    assert r.returncode != 0
    for w in words:
        assert w in r.stdout + r.stderr, r.stdout + r.stderr
    assert not (tmp_path / "results").exists()


#: the shipped overlays of config/config.yaml that define a study (each README line `--configfile config/X.yaml`)
OVERLAYS = sorted(f[:-5] for f in os.listdir(os.path.join(ROOT, "config"))
                  if f.endswith(".yaml") and f != "config.yaml"
                  and "study" in (yaml.safe_load(open(os.path.join(ROOT, "config", f))) or {}))


def _case_files(workdir):
    runs = workdir / "results" / "runs"
    return {p.name: p.read_text() for p in sorted(runs.glob("*.yaml"))}


def test_every_study_overlay_is_found():
    assert {"smoke", "preview", "paper"} <= set(OVERLAYS)


@pytest.mark.parametrize("overlay", OVERLAYS)
def test_an_overlay_gives_the_same_cases_from_the_root_and_from_another_directory(tmp_path, overlay):
    """``snakemake --cores 2 --configfile config/X.yaml`` run from (a copy of) the repository root,
    and the same with ``-s ROOT/Snakefile --directory OTHER``: both merge X over config/config.yaml
    and write the same case files (``--until case_file`` stops before the solver)."""
    root, other = tmp_path / "root", tmp_path / "other"
    other.mkdir()
    shutil.copytree(ROOT, root, ignore=shutil.ignore_patterns(".git", "results", "solver", "tests", "docs", ".snakemake",
                                                                "__pycache__", "*.egg-info"))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p))
    base = [sys.executable, "-m", "snakemake", "--cores", "2", "--until", "case_file", "--quiet"]
    runs = [(base + ["--configfile", f"config/{overlay}.yaml"], root),
            (base + ["-s", str(root / "Snakefile"), "--directory", str(other), "--configfile",
                     str(root / "config" / f"{overlay}.yaml")], tmp_path)]
    for cmd, cwd in runs:
        r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300, env=env)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    here, there = _case_files(root), _case_files(other)
    merged = study.deep_merge(default_config(), yaml.safe_load(open(root / "config" / f"{overlay}.yaml")))
    expected = {f"{n}.yaml" for n in study.study_cases(merged)}
    assert len(expected) >= 9 and here == there and set(here) >= expected


def test_the_phi_overlay_runs_the_default_study_at_phi_0_062_with_its_replicas():
    """config/phi0.062.yaml: the 9 points at phi = 0.062, the 4 of replicas_at with 3 runs each, the
    default profile, and figure panels that all name one of its points."""
    merged = study.deep_merge(default_config(), yaml.safe_load(open(os.path.join(ROOT, "config", "phi0.062.yaml"))))
    cases = study.study_cases(merged)
    assert len(cases) == 9 + 2 * 4 and all("_phi0.062_" in n for n in cases)
    assert {"triplet_phi0.062_h0_r3", "doublet_phi0.062_h0.3_r3"} <= set(cases)
    assert merged["profile"] == default_config()["profile"]
    points = {tuple(p) for p in study.study_points(merged["study"])}
    panels = merged["figures"]
    for key, value in panels.items():
        for p in (value if isinstance(value[0], list) else [value]):
            assert (p[0], float(p[1]), float(p[2])) in points, (key, p)


def test_lint_is_clean():
    r = subprocess.run([sys.executable, "-m", "snakemake", "--lint", "-s", os.path.join(ROOT, "Snakefile")],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Lints for" not in r.stdout + r.stderr, r.stdout + r.stderr


# -- end to end, with the solver --
def test_a_stopped_run_resumes_from_its_checkpoint(tmp_path):
    config = smoke_config()
    config["study"] = {"agglomerate": ["doublet"], "phi": [0.062], "h_over_H": [0.0]}
    config["cases"] = []
    name = "doublet_phi0.062_h0"
    target = f"results/runs/{name}.nc"
    stopped = dict(config, stop_after_steps=20)
    r = snakemake(tmp_path, stopped, "--cores", "1", target)
    assert r.returncode != 0  # stopped early: not taken as done
    part = tmp_path / "results" / "runs" / f"{name}.part.nc"
    assert (tmp_path / f"{part}.ckpt.npz").exists() and part.exists() and not (tmp_path / target).exists()
    r = snakemake(tmp_path, config, "--cores", "1", target)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "resumed from" in (tmp_path / "results" / "logs" / f"{name}.log").read_text()
    assert not part.exists() and not os.path.exists(f"{part}.ckpt.npz")
    straight = tmp_path / "straight"
    straight.mkdir()
    r = snakemake(straight, config, "--cores", "1", target)
    assert r.returncode == 0, r.stdout + r.stderr
    with xr.open_dataset(tmp_path / target) as a, xr.open_dataset(straight / target) as b:
        assert a.attrs["status"] == "complete"
        assert (a.Fn_star_counts.values == b.Fn_star_counts.values).all()
        assert float(a.Fn_star_pooled_sum) == float(b.Fn_star_pooled_sum)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """The smoke workflow run whole once in a scratch directory: (workdir, config, result)."""
    workdir = tmp_path_factory.mktemp("smoke")
    config = copy.deepcopy(smoke_config())
    return workdir, config, snakemake(workdir, config, "--cores", "2", timeout=900)


def test_smoke_workflow_end_to_end(smoke_run):
    tmp_path, config, r = smoke_run
    assert r.returncode == 0, r.stdout[-5000:] + r.stderr[-5000:]
    import pandas as pd

    res = tmp_path / "results"
    summary = pd.read_csv(res / "tables" / "summary.csv")
    assert len(summary) == 27 and (summary.status == "complete").all()
    assert (summary.n_agglomerates >= 1).all() and (summary.samples > 0).all()
    assert (summary.Fn_min <= summary.Fn_p01).all() and (summary.Fn_p99 <= summary.Fn_max).all()
    trends = pd.read_csv(res / "tables" / "trends.csv")
    # one replica per point: no interval anywhere, every comparison untestable
    assert trends.finding.nunique() == 5 and set(trends.verdict) == {"untestable"}
    detail = pd.read_csv(res / "tables" / "trends_detail.csv")
    assert len(detail) > 0 and (detail.verdict == "untestable").all()
    runs = pd.read_csv(res / "tables" / "summary_runs.csv")
    assert len(runs) == 27 and {"rate_gt10", "blockmax_abs_mean", "equilibrated_t_star", "code_commit"} <= set(runs.columns)
    assert {"Fn_std_lo", "Fn_std_hi", "P_gt10_lo", "tau_int", "n_batches", "stationary"} <= set(summary.columns)
    assert (res / "tables" / "breakage.csv").exists()
    single = pd.read_csv(res / "tables" / "summary_single_phase.csv")
    assert list(single.case) == ["smoke_uniform", "smoke_h0.3"] and single.u_bulk[1] < single.u_bulk[0]
    for n in (2, 3, 4, 5, 6):
        assert (res / "figures" / f"fig{n}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for name in study.study_cases(config):
        assert (res / "runs" / f"{name}.yaml").exists()
    # the table says where an interval is not possible: one replica per point
    assert (summary.replicas == 1).all() and (summary.interval_from.str.startswith("none")).all()


def _clone(dest):
    """A fresh copy of the checkout (no git data, results or tests): the workflow and its solver."""
    shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(".git", "results", "tests", "docs", ".snakemake",
                                                               "__pycache__", "*.egg-info"))
    return dest


def test_a_changed_default_reruns_the_cases_and_an_unchanged_one_none(smoke_run, tmp_path):
    """After the smoke workflow: its case files and each run's stored case are the resolved case
    (every key with the solver's defaults); from a fresh copy of the checkout, ``snakemake -n``
    schedules no solver job, and after one default of solver/data/case.schema.yaml changes
    (``initial_agglomerate_motion``: flow -> rest), every solver job again."""
    from solver.case import schema as case_schema

    workdir, config, r = smoke_run
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    runs = workdir / "results" / "runs"
    name = "doublet_phi0.062_h0"
    written = yaml.safe_load((runs / f"{name}.yaml").read_text())
    assert written == case_schema.validate(written) and written["initial_agglomerate_motion"] == "flow"
    with xr.open_dataset(runs / f"{name}.nc") as ds:
        assert yaml.safe_load(ds.attrs["case_yaml"]) == written
        assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?|unknown", ds.attrs["code_commit"])
    clone = _clone(tmp_path / "clone")
    env = dict(os.environ, PYTHONPATH=str(clone))
    cfg = workdir / "config.yaml"

    def dry():
        cmd = [sys.executable, "-m", "snakemake", "-n", "--cores", "2", "-s", str(clone / "Snakefile"),
               "--directory", str(workdir), "--configfile", str(cfg)]
        # cwd: not this checkout, whose solver `python -m` would put first on the path
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
        return scheduled(out.stdout)

    assert dry() == []
    schema_file = clone / "solver" / "data" / "case.schema.yaml"
    text = schema_file.read_text()
    block = text[text.index("  initial_agglomerate_motion:"):]
    block = block[:block.index("default: flow") + len("default: flow")]
    schema_file.write_text(text.replace(block, block.replace("default: flow", "default: rest")))
    every = set(study.study_cases(config)) | set(config["cases"])
    assert set(dry()) == every
