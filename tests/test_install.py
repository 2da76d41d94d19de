"""``pip install .`` (not editable) ships a complete package: installed into a scratch virtual
environment, the solver reads every data file it ships (the case schema, the calibrated
lubrication table of ``solver/particles/data/``, the hydrodynamic-radius table of
``solver/ibm/data/``) from the installed package, runs a tiny case of the calibrated lubrication
law from a directory outside the checkout, and its netCDF reads back. The case is the granular
box (the lubrication law without a fluid: its kernels compile from the new location's empty
cache in a fifth of the time of a coupled case's; the coupled scenes run through the same CLI in
tests/test_cli_scenes.py)."""
import os
import shutil
import subprocess
import venv

import numpy as np
import xarray as xr
import yaml

from tests.test_cli_scenes import CASES

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_a_non_editable_install_runs_the_calibrated_lubrication_case(tmp_path):
    env_dir = tmp_path / "venv"
    # the project's dependencies come from this interpreter's site-packages; the package itself
    # is built (pip's isolated build with setuptools) and installed into the venv, which comes
    # first on its sys.path
    venv.create(env_dir, system_site_packages=True, with_pip=True)
    py = str(env_dir / "bin" / "python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    # the tracked files only, as a fresh clone has them: no build/ or *.egg-info of an earlier
    # install, whose file lists could hide a file that package-data leaves out
    src = tmp_path / "src"
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for rel in filter(None, tracked.split("\0")):
        if os.path.exists(os.path.join(ROOT, rel)):
            os.makedirs(src / os.path.dirname(rel), exist_ok=True)
            shutil.copy2(os.path.join(ROOT, rel), src / rel)
    r = subprocess.run([py, "-m", "pip", "install", "-q", "--no-deps", str(src)],
                       capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run([py, "-c", "import solver; print(solver.__file__)"], capture_output=True, text=True,
                           env=env, cwd=work)
    assert where.returncode == 0 and where.stdout.strip().startswith(str(env_dir)), where.stdout + where.stderr
    tables = subprocess.run([py, "-c", "from solver.case import schema; from solver.ibm import radius_table; "
                             "from solver.particles import squeeze; "
                             "print(len(schema.schema()), len(radius_table.load_table()['entries']), "
                             "squeeze.read_table()[2].shape, radius_table.TABLE_PATH, squeeze.TABLE_PATH)"],
                            capture_output=True, text=True, env=env, cwd=work)
    assert tables.returncode == 0, tables.stderr[-3000:]
    assert tables.stdout.count(str(env_dir)) == 2, tables.stdout  # both tables from the installed package
    spec = dict(CASES["granular_box"], interactions={"prefactor": "calibrated"})
    (work / "case.yaml").write_text(yaml.safe_dump(spec))
    r = subprocess.run([py, "-m", "solver", "run", "case.yaml", "--out", "case.nc", "--threads", "1"],
                       capture_output=True, text=True, env=env, cwd=work)
    assert r.returncode == 0, r.stderr[-3000:]
    with xr.open_dataset(work / "case.nc") as ds:
        assert ds.attrs["status"] == "complete"
        assert yaml.safe_load(ds.attrs["case_yaml"])["interactions"]["prefactor"] == "calibrated"
        # spheres met (each collision an event), so the lubrication law acted on their approach
        assert ds.sizes["time"] >= 2 and ds.sizes["event"] > 0
        assert bool(np.isfinite(ds.kinetic_energy_solids).all()) and float(ds.kinetic_energy_solids.max()) > 0
