"""Run output: time series and snapshots collected in memory and written as netCDF through xarray.

The file is rewritten whole (to a temporary name, then renamed) at every checkpoint and at the
end, so a run killed at any moment leaves the last complete file readable. Every variable has
``units`` and ``long_name``.
"""
import os

import numpy as np
import xarray as xr


class Series:
    """Samples of named variables along ``time``; each variable has fixed trailing dimensions."""

    def __init__(self):
        self.meta = {}  # name -> (dims, units, long_name)
        self.data = {}  # name -> list of samples
        self.coords = {}  # dim -> (values, units, long_name)
        self.statics = {}  # name -> (dims, values, units, long_name): not sampled, not checkpointed

    def declare(self, name, dims, units, long_name):
        self.meta[name] = (tuple(dims), units, long_name)
        self.data.setdefault(name, [])

    def static(self, name, dims, values, units, long_name):
        self.statics[name] = (tuple(dims), np.asarray(values), units, long_name)

    def coord(self, dim, values, units, long_name):
        self.coords[dim] = (np.asarray(values), units, long_name)

    def append(self, **values):
        for name, v in values.items():
            self.data[name].append(np.asarray(v))

    def __len__(self):
        lens = {len(v) for k, v in self.data.items() if self.meta[k][0][:1] == ("time",)}
        return lens.pop() if lens else 0

    def truncate(self, n):
        """Keep the first ``n`` samples of every time-dependent variable (resume)."""
        for k, v in self.data.items():
            if self.meta[k][0][:1] == ("time",):
                del v[n:]

    def state(self):
        """Arrays for a checkpoint."""
        out = {}
        for k, v in self.data.items():
            dims = self.meta[k][0]
            shape = (0,) + tuple(1 for _ in dims[1:])
            out[k] = np.stack(v) if v else np.zeros(shape)
        return out

    def restore(self, arrays):
        for k in self.data:
            if k in arrays:
                self.data[k] = list(arrays[k])

    def dataset(self, attrs):
        ds = xr.Dataset(attrs=_clean_attrs(attrs))
        for dim, (vals, units, long_name) in self.coords.items():
            ds.coords[dim] = xr.DataArray(vals, dims=(dim,), attrs={"units": units, "long_name": long_name})
        for k, (dims, vals, units, long_name) in self.statics.items():
            if vals.dtype == object:
                vals = vals.astype(str)
            ds[k] = xr.DataArray(vals, dims=dims, attrs={"units": units, "long_name": long_name})
        for k, (dims, units, long_name) in self.meta.items():
            v = self.data[k]
            if v:
                arr = np.stack(v)
            else:
                arr = np.zeros((0,) + tuple(ds.sizes.get(d, 0) for d in dims[1:]))
            ds[k] = xr.DataArray(arr, dims=dims, attrs={"units": units, "long_name": long_name})
        return ds


def _clean_attrs(attrs):
    """netCDF attributes must be numbers, strings or 1-D arrays."""
    out = {}
    for k, v in attrs.items():
        if v is None:
            out[k] = "none"
        elif isinstance(v, bool):
            out[k] = int(v)
        elif isinstance(v, (int, float, str, np.number)):
            out[k] = v
        elif isinstance(v, (list, tuple, np.ndarray)):
            arr = np.asarray(v)
            out[k] = arr if arr.dtype.kind in "iuf" and arr.ndim == 1 else str(list(v))
        else:
            out[k] = str(v)
    return out


def flatten(d, prefix=""):
    """Nested dict -> flat dict with dotted keys (for netCDF attributes)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def write(path, series, attrs):
    """Write the series as netCDF atomically (temporary file, then rename)."""
    ds = series.dataset(attrs)
    tmp = f"{path}.tmp"
    encoding = {k: {"zlib": True, "complevel": 1} for k in ds.data_vars if ds[k].dtype.kind == "f"}
    ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    os.replace(tmp, path)
