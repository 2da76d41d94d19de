"""The Snakemake workflow on the smoke configuration (tiny cases), in a scratch directory."""
import os
import subprocess
import sys

import pandas as pd

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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
