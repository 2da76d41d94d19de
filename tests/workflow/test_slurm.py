"""The workflow through the SLURM profile (``--profile profiles/slurm``, snakemake-executor-plugin-slurm)
on a real scheduler: the smoke workflow end to end with every solver job submitted by sbatch, and a
job that SLURM rejects stopping the workflow with SLURM's reason.

Marked ``slurm`` and run on demand only; on a machine with root and Debian's packages::

    bash scripts/slurm_local.sh && python -m pytest -m slurm     # a one-node SLURM, then these tests

``scripts/slurm_local.sh`` installs the executor plugin (the ``slurm`` extra) as well. The README's
test command (``python -m pytest -q``, whose ``-m 'not slow'`` does not name ``slurm``) skips them
with the command above as its reason, even where a SLURM is up (they take minutes); asked for with
``-m slurm`` they skip, saying why, where no SLURM responds (no ``sinfo``, no node up) or the plugin
is missing.
"""
import os
import re
import shutil
import subprocess

import pytest

from tests.workflow.test_workflow import ROOT, smoke_config, snakemake, study

pytestmark = pytest.mark.slurm

PROFILE = os.path.join(ROOT, "profiles", "slurm")
HOW = "bash scripts/slurm_local.sh brings up a one-node SLURM"


def _slurm(*args, timeout=30):
    return subprocess.run(list(args), capture_output=True, text=True, timeout=timeout)


def _asked(config):
    """Whether the mark expression names the marker (``-m slurm``, ``-m 'slurm or slow'``), not
    only lets it through (the default ``-m 'not slow'``)."""
    expr = config.option.markexpr or ""
    return re.search(r"\bslurm\b", expr) is not None and re.search(r"\bnot\s+slurm\b", expr) is None


@pytest.fixture(scope="module", autouse=True)
def slurm_cluster(request):
    """Skip (with the reason) unless asked for, a SLURM controller answers with a usable node and
    the executor plugin imports; returns the largest node's memory in MB."""
    if not _asked(request.config):
        pytest.skip("on demand only (minutes on a scheduler): bash scripts/slurm_local.sh && python -m pytest -m slurm")
    if shutil.which("sinfo") is None or shutil.which("sbatch") is None:
        pytest.skip(f"no SLURM on this machine (sinfo/sbatch not found); {HOW}")
    pytest.importorskip("snakemake_executor_plugin_slurm",
                        reason="the Snakemake SLURM executor plugin is not installed: pip install -e '.[slurm]'")
    try:
        r = _slurm("sinfo", "-h", "-N", "-o", "%T %m")
    except subprocess.TimeoutExpired:
        r = None
    if r is None or r.returncode != 0:
        pytest.skip(f"SLURM does not respond (sinfo: {r.stderr.strip() if r else 'timed out'}); {HOW}")
    nodes = [line.split() for line in r.stdout.splitlines() if line.strip()]
    # a node that does not respond is "idle*" (a suffix), one drained or down is "drained" or "down"
    up = [int(mem.rstrip("+")) for state, mem in nodes if state in ("idle", "mixed", "allocated", "completing")]
    if not up:
        pytest.skip(f"no SLURM node up (sinfo: {r.stdout.strip() or 'no nodes'}); {HOW}")
    return max(up)


def _submissions(log):
    """{snakemake jobid: SLURM jobid} of the jobs the plugin submitted, and {snakemake jobid: rule}
    of every job that was to run on the cluster (``rule X:`` blocks; ``localrule`` ones run here)."""
    submitted = {int(a): b for a, b in re.findall(r"Job (\d+) has been submitted with SLURM jobid (\d+)", log)}
    remote, current = {}, None
    for line in log.splitlines():
        m = re.match(r"^(local)?rule (\w+):", line)
        if m:
            current = None if m.group(1) else m.group(2)
        m = re.match(r"^\s+jobid: (\d+)", line)
        if m and current:
            remote[int(m.group(1))] = current
            current = None
    return submitted, remote


def _accounting(run_id):
    """{SLURM jobid: (state, comment)} of the jobs of one Snakemake run (its jobs are named by the
    run ID), from SLURM's accounting; None where sacct does not answer."""
    r = _slurm("sacct", "-X", "-n", "-P", "--starttime", "now-2days", "--name", run_id,
               "--format=JobIDRaw,State,Comment")
    if r.returncode != 0:
        return None
    rows = [line.split("|", 2) for line in r.stdout.splitlines() if line.strip()]
    return {jobid: (state, comment) for jobid, state, comment in rows}


def test_smoke_workflow_through_the_slurm_profile(tmp_path):
    config = smoke_config()
    r = snakemake(tmp_path, config, "--profile", PROFILE, timeout=1800)
    log = r.stdout + r.stderr
    assert r.returncode == 0, log[-6000:]
    import pandas as pd

    res = tmp_path / "results"
    cases = list(study.study_cases(config))
    summary = pd.read_csv(res / "tables" / "summary.csv")
    assert sorted(summary.case) == sorted(cases) and (summary.status == "complete").all()
    assert (summary.n_agglomerates >= 1).all() and (summary.samples > 0).all()
    assert (summary.Fn_min <= summary.Fn_p01).all() and (summary.Fn_p99 <= summary.Fn_max).all()
    assert pd.read_csv(res / "tables" / "trends.csv").finding.nunique() == 5
    assert len(pd.read_csv(res / "tables" / "breakage.csv")) > 0
    single = pd.read_csv(res / "tables" / "summary_single_phase.csv")
    assert list(single.case) == config["cases"]
    for n in (2, 3, 4, 5, 6):
        assert (res / "figures" / f"fig{n}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (res / "figures" / f"fig{n}.pdf").read_bytes()[:5] == b"%PDF-"
    assert (res / "figures" / "breakage_rate.pdf").stat().st_size > 1000

    # every job that was not a localrule went through sbatch, once, and SLURM ran it to completion
    submitted, remote = _submissions(log)
    assert set(submitted) == set(remote), (sorted(submitted), sorted(remote))
    rules = sorted(remote.values())
    assert rules.count("run_case") == len(cases) + len(config["cases"]) and rules.count("warmup") == 1, rules
    run_id = re.search(r"SLURM run ID: (\S+)", log).group(1)
    jobs = _accounting(run_id)
    assert jobs is not None, "sacct does not answer (the local cluster has accounting: scripts/slurm_local.sh)"
    assert set(jobs) == set(submitted.values()), (sorted(jobs), sorted(submitted.values()))
    assert {state for state, _ in jobs.values()} == {"COMPLETED"}, jobs
    comments = {comment for _, comment in jobs.values()}
    for name in [*cases, *config["cases"]]:
        assert f"rule_run_case_wildcards_{name}" in comments, name


def test_a_job_slurm_rejects_stops_the_workflow_with_slurms_reason(tmp_path, slurm_cluster):
    """The first cluster job (the kernel warm-up) asks for ten times the memory of the largest node:
    sbatch refuses it, the profile's one retry is refused too, and the workflow stops before any
    solver job with SLURM's own words in its log."""
    huge = 10 * slurm_cluster
    r = snakemake(tmp_path, smoke_config(), "--profile", PROFILE, "--set-resources", f"warmup:mem_mb={huge}",
                  timeout=900)
    log = r.stdout + r.stderr
    assert r.returncode != 0, log[-6000:]
    assert "SLURM sbatch failed" in log, log[-6000:]
    assert "Requested node configuration is not available" in log, log[-6000:]
    assert "Memory specification can not be satisfied" in log, log[-6000:]
    assert f"--mem {huge}" in log
    assert not re.search(r"has been submitted with SLURM jobid", log)
    assert not (tmp_path / "results" / ".kernels_compiled").exists()
    assert not list((tmp_path / "results" / "runs").glob("*.nc"))
