"""The Snakemake workflow on the smoke configuration (tiny cases), in a scratch directory."""
import os
import subprocess
import sys

import pandas as pd

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_smoke_workflow(tmp_path):
    cmd = [sys.executable, "-m", "snakemake", "--cores", "2", "-s", os.path.join(ROOT, "Snakefile"),
           "--directory", str(tmp_path), "--configfile", os.path.join(ROOT, "config", "smoke.yaml"),
           "--config", f"case_dir={os.path.join(ROOT, 'config', 'smoke')}", "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    table = pd.read_csv(tmp_path / "results" / "summary_single_phase.csv")
    assert list(table.case) == ["smoke_uniform", "smoke_h0.3"]
    assert (table.status == "complete").all()
    # the contraction lowers the flow rate at equal body force
    assert table.u_bulk[1] < table.u_bulk[0]
    assert abs(table.u_bulk_over_f0H2_mu[0] / 0.035144 - 1) < 0.005
    parts = pd.read_csv(tmp_path / "results" / "summary_particles.csv")
    assert list(parts.case) == ["smoke_doublets"] and (parts.status == "complete").all()
    row = parts.iloc[0]
    assert row.agglomerate == "doublet" and row.contacts == row.n_agglomerates  # one contact per doublet
    assert row.samples == row.contacts * 11  # samples at t* = 0.5, 0.6, ..., 1.5 (after the spin-up)
    assert row.Fn_p01 <= row.Fn_p50 <= row.Fn_p99 <= row.Fn_max_tensile
    assert row.max_overlap_over_a < 0.01
    for fig in ("fn_timeseries.png", "fn_pdf.png", "flow_smoke_doublets.png"):
        assert (tmp_path / "results" / "figures" / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_case_stops_the_workflow_before_any_job(tmp_path):
    (tmp_path / "cases").mkdir()
    (tmp_path / "cases" / "bad.yaml").write_text("agglomerate: doublet\nphi: 0.9\n")
    (tmp_path / "config.yaml").write_text(f"cases: [bad]\ncase_dir: {tmp_path / 'cases'}\n")
    cmd = [sys.executable, "-m", "snakemake", "--cores", "1", "-s", os.path.join(ROOT, "Snakefile"),
           "--directory", str(tmp_path), "--configfile", str(tmp_path / "config.yaml"), "-q", "-n"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode != 0
    assert "phi" in r.stdout + r.stderr and "bad" in r.stdout + r.stderr
    assert not (tmp_path / "results").exists()
