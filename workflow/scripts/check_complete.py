"""Exit non-zero unless a solver netCDF says ``status = complete`` (a job stopped early by
``--stop-after-steps`` exits 0 with status "interrupted": the workflow must not take it as done)."""
import sys

import xarray as xr


def status(path):
    with xr.open_dataset(path) as ds:
        return str(ds.attrs.get("status", "missing"))


if __name__ == "__main__":
    got = status(sys.argv[1])
    if got != "complete":
        print(f"{sys.argv[1]}: status {got!r}; rerun the workflow to resume from the checkpoint", file=sys.stderr)
        sys.exit(1)
