"""The netCDF writer (solver/io/netcdf.py): records appended along unlimited dimensions, a resumed
file written on from its checkpointed counts, the attribute conventions, and a file that stays
readable when its process is killed."""
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import xarray as xr

import solver
from solver.io import netcdf


def _layout():
    lay = netcdf.Layout()
    lay.dim("time")
    lay.coord("contact", np.arange(3), "1", "contact index")
    lay.record("t_star", ("time",), "1", "time t gamma_w")
    lay.record("Fn_star", ("time", "contact"), "1", "normal force", np.float32)
    lay.time_coordinate("time", "t_star")
    lay.static("kind", ("agg",), np.array(["doublet", "triplet"], dtype=object), "1", "shape")
    return lay


def test_records_append_and_read_back(tmp_path):
    path = tmp_path / "a.nc"
    w = netcdf.Writer(str(path), _layout(), {"case.phi": 0.1, "flag": True, "none": None})
    for i in range(5):
        w.append("time", t_star=0.1 * i, Fn_star=np.full(3, i, np.float32))
    w.append_block("time", t_star=np.array([0.5, 0.6]), Fn_star=np.ones((2, 3)))
    w.put("total", (), np.int64(7), "1", "a running total")
    w.put("total", (), np.int64(8), "1", "a running total")
    w.close()
    ds = xr.open_dataset(path)
    assert ds.sizes["time"] == 7 and "t_star" in ds.coords
    np.testing.assert_allclose(ds.t_star.values, [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    assert ds.Fn_star.dtype == np.float32 and float(ds.Fn_star[3, 1]) == 3.0
    assert int(ds.total) == 8 and list(ds.kind.values) == ["doublet", "triplet"]
    assert ds.attrs["Conventions"] == "CF-1.8" and ds.attrs["case_phi"] == 0.1
    assert ds.attrs["flag"] == 1 and ds.attrs["none"] == "none"
    assert not any("." in k for k in ds.attrs)
    # provenance: the commit of this checkout (40 hex digits, "+dirty" with local changes)
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?|unknown", ds.attrs["code_commit"])
    assert ds.attrs["code_commit"] == solver.code_commit()
    for v in list(ds.data_vars) + list(ds.coords):
        assert ds[v].attrs["units"] and ds[v].attrs["long_name"], v


def test_reopened_file_goes_on_from_the_checkpointed_count(tmp_path):
    path = str(tmp_path / "b.nc")
    w = netcdf.Writer(path, _layout(), {})
    for i in range(6):
        w.append("time", t_star=float(i), Fn_star=np.full(3, i))
    w.close()
    # the checkpoint was taken after 4 records: records 4 and 5 are written again
    w = netcdf.Writer(path, _layout(), {"status": "running"}, counts={"time": 4})
    for i in range(4, 8):
        w.append("time", t_star=float(i), Fn_star=np.full(3, 10 * i))
    w.close()
    ds = xr.open_dataset(path)
    np.testing.assert_array_equal(ds.t_star.values, np.arange(8.0))
    np.testing.assert_array_equal(ds.Fn_star.values[:, 0], [0, 1, 2, 3, 40, 50, 60, 70])


def test_a_record_along_a_fixed_dimension_is_refused():
    lay = netcdf.Layout()
    lay.dim("contact", 3)
    with pytest.raises(ValueError, match="unlimited"):
        lay.record("x", ("contact",), "1", "x")


def test_file_of_a_killed_process_stays_readable(tmp_path):
    path = tmp_path / "k.nc"
    script = textwrap.dedent(f"""
        import os, signal, numpy as np
        from solver.io import netcdf
        lay = netcdf.Layout(); lay.dim("time"); lay.record("t_star", ("time",), "1", "t")
        w = netcdf.Writer({str(path)!r}, lay, {{"status": "running"}})
        for i in range(300):
            w.append("time", t_star=float(i))
            if i == 199:
                w.sync()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    r = subprocess.run([sys.executable, "-c", script])
    assert r.returncode == -9
    ds = xr.open_dataset(path)
    assert ds.attrs["status"] == "running"
    assert ds.sizes["time"] >= 200 and np.array_equal(ds.t_star.values[:200], np.arange(200.0))


def test_the_commit_is_dirty_only_where_a_file_a_run_can_read_differs(tmp_path):
    """``+dirty`` names a change a run could have read (code, config); a report generated in the
    checkout (docs/) or an edited Markdown page leaves the commit clean; no git: ``unknown``."""
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    (tmp_path / "pkg").mkdir()
    (tmp_path / "docs" / "data").mkdir(parents=True)
    files = {"pkg/kernel.py": "x = 1\n", "config.yaml": "a: 1\n", "README.md": "r\n", "pkg/NOTES.md": "n\n",
             "docs/data/table.csv": "1\n"}
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    git("init", "-q")
    git("add", ".")
    git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "start")
    head = subprocess.run(["git", "-C", str(tmp_path), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    pkg = str(tmp_path / "pkg")
    assert solver.checkout_commit(pkg) == head
    for name in ("docs/data/table.csv", "README.md", "pkg/NOTES.md"):
        (tmp_path / name).write_text("changed\n")
    (tmp_path / "untracked.py").write_text("y = 2\n")
    assert solver.checkout_commit(pkg) == head
    git("checkout", "-q", "--", ".")
    for name in ("pkg/kernel.py", "config.yaml"):
        (tmp_path / name).write_text("changed\n")
        assert solver.checkout_commit(pkg) == head + "+dirty", name
        git("checkout", "-q", "--", name)
    outside = tmp_path.parent / f"{tmp_path.name}-nogit"
    outside.mkdir()
    assert solver.checkout_commit(str(outside)) == "unknown"
