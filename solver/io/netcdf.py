"""netCDF output of every scene: one set of conventions, two ways to write.

- :class:`Writer` appends records to an open NETCDF4 file (unlimited record dimensions such as
  ``time``), so the I/O of a long run grows with its length, not with its square. The file is
  synced at every checkpoint; a resumed run reopens it and writes on from the record counts stored
  in its checkpoint.
- :func:`write_dataset` writes a finished ``xarray.Dataset`` atomically (temporary name, then
  rename), for scenes that run in memory (the dry granular box).

Both apply the same conventions: a ``Conventions`` attribute, attribute names without dots,
attribute values netCDF can hold, and ``units`` (UDUNITS strings; ``"1"`` for dimensionless and
lattice quantities, whose ``long_name`` says "lattice units") and ``long_name`` on every variable.
"""
import os

import netCDF4
import numpy as np

from .. import code_commit

CONVENTIONS = "CF-1.8"
#: aim of the chunk size of record variables, in bytes
CHUNK_BYTES = 1 << 16


def flatten(d, prefix="", sep="_"):
    """Nested dict -> flat dict, keys joined by ``sep`` (attribute names carry no dots)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + sep, sep))
        else:
            out[key] = v
    return out


def clean_attrs(attrs):
    """Attribute values netCDF can hold: numbers, strings, 1-D numeric arrays (booleans as 0/1);
    every file also records the commit of the code that wrote it (``code_commit``, unless given)."""
    out = {"Conventions": CONVENTIONS, "code_commit": code_commit()}
    for k, v in attrs.items():
        k = k.replace(".", "_")
        if v is None:
            out[k] = "none"
        elif isinstance(v, (bool, np.bool_)):
            out[k] = int(v)
        elif isinstance(v, (int, float, str, np.number)):
            out[k] = v
        elif isinstance(v, (list, tuple, np.ndarray)):
            arr = np.asarray(v)
            out[k] = arr if arr.dtype.kind in "iuf" and arr.ndim == 1 and arr.size else str(list(v))
        else:
            out[k] = str(v)
    return out


def write_dataset(path, ds, attrs=None):
    """Write ``ds`` (with ``attrs`` added) atomically, float variables lightly compressed."""
    ds = ds.copy()
    ds.attrs = clean_attrs({**ds.attrs, **(attrs or {})})
    encoding = {k: {"zlib": True, "complevel": 1} for k in ds.data_vars if ds[k].dtype.kind == "f"}
    tmp = f"{path}.tmp"
    ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
    os.replace(tmp, path)


class Layout:
    """What a file holds: dimensions, coordinates, static arrays and record variables.

    A record variable grows along its first dimension, which must be declared unlimited
    (``size=None``); all its other dimensions have fixed sizes."""

    def __init__(self):
        self.dims = {}  # name -> size (None: unlimited)
        self.coords = {}  # dim -> (values, units, long_name)
        self.statics = {}  # name -> (dims, values, units, long_name)
        self.records = {}  # name -> (dims, units, long_name, dtype)
        self.record_coords = {}  # record dim -> name of the variable that is its coordinate

    def dim(self, name, size=None):
        self.dims[name] = None if size is None else int(size)

    def coord(self, dim, values, units, long_name):
        values = np.asarray(values)
        self.dims.setdefault(dim, values.size)
        self.coords[dim] = (values, units, long_name)

    def static(self, name, dims, values, units, long_name):
        values = np.asarray(values)
        for d, n in zip(dims, values.shape):
            self.dims.setdefault(d, n)
        self.statics[name] = (tuple(dims), values, units, long_name)

    def time_coordinate(self, dim, name):
        """Make record variable ``name`` the coordinate of the other records along ``dim``
        (through their ``coordinates`` attribute: xarray reads it as a coordinate)."""
        self.record_coords[dim] = name

    def record(self, name, dims, units, long_name, dtype=np.float64):
        if self.dims.get(dims[0], 0) is not None:
            raise ValueError(f"record variable {name}: first dimension {dims[0]!r} must be unlimited")
        self.records[name] = (tuple(dims), units, long_name, np.dtype(dtype))


def _nc_dtype(values):
    values = np.asarray(values)
    if values.dtype.kind in "OUS":
        return str
    if values.dtype == np.bool_:
        return np.int8
    return values.dtype


class Writer:
    """An open NETCDF4 file laid out by a :class:`Layout`, written record by record.

    ``counts`` (per record dimension) reopens an existing file of the same layout and goes on
    writing after that many records (a resumed run: records beyond the checkpoint are rewritten)."""

    def __init__(self, path, layout, attrs, counts=None):
        self.path, self.layout = path, layout
        if counts is None:
            self.nc = netCDF4.Dataset(path, "w", format="NETCDF4")
            self._create(attrs)
            self.counts = {d: 0 for d, n in layout.dims.items() if n is None}
        else:
            self.nc = netCDF4.Dataset(path, "a")
            self.counts = {d: int(counts.get(d, 0)) for d, n in layout.dims.items() if n is None}
            self.set_attrs(attrs)

    def _create(self, attrs):
        nc, lay = self.nc, self.layout
        for d, n in lay.dims.items():
            nc.createDimension(d, n)
        for d, (vals, units, long_name) in lay.coords.items():
            self._variable(d, (d,), _nc_dtype(vals), units, long_name)[:] = vals
        for k, (dims, vals, units, long_name) in lay.statics.items():
            v = self._variable(k, dims, _nc_dtype(vals), units, long_name)
            v[:] = vals.astype(str) if vals.dtype.kind in "OU" else vals
        for k, (dims, units, long_name, dtype) in lay.records.items():
            trailing = [lay.dims[d] for d in dims[1:]]
            per_record = max(1, int(np.prod(trailing))) * dtype.itemsize
            chunks = [max(1, CHUNK_BYTES // per_record)] + [max(1, n) for n in trailing]
            v = self._variable(k, dims, dtype, units, long_name, chunksizes=chunks, zlib=dtype.kind == "f")
            coord = lay.record_coords.get(dims[0])
            if coord is not None and coord != k:
                v.setncattr("coordinates", coord)
        self.set_attrs(attrs)

    def _variable(self, name, dims, dtype, units, long_name, **kw):
        v = self.nc.createVariable(name, dtype, dims, **kw)
        v.setncatts({"units": units, "long_name": long_name})
        return v

    def append(self, dim, **values):
        """One record of the named variables (all along ``dim``) at the next index of ``dim``."""
        i = self.counts[dim]
        for k, val in values.items():
            self.nc.variables[k][i] = val
        self.counts[dim] = i + 1

    def append_block(self, dim, **values):
        """Several records at once (arrays whose first axis runs along ``dim``)."""
        i = self.counts[dim]
        n = None
        for k, val in values.items():
            val = np.asarray(val)
            n = val.shape[0] if n is None else n
            if val.shape[0] != n:
                raise ValueError(f"append_block: {k} has {val.shape[0]} records, expected {n}")
            if n:
                self.nc.variables[k][i:i + n] = val
        self.counts[dim] = i + (n or 0)

    def put(self, name, dims, values, units, long_name):
        """A non-record variable, created on first use and overwritten after (running statistics)."""
        values = np.asarray(values)
        if name not in self.nc.variables:
            for d, n in zip(dims, values.shape):
                if d not in self.nc.dimensions:
                    self.nc.createDimension(d, n)
            self._variable(name, dims, _nc_dtype(values), units, long_name)
        self.nc.variables[name][...] = values

    def set_attrs(self, attrs):
        self.nc.setncatts(clean_attrs(attrs))

    def sync(self):
        self.nc.sync()

    def close(self):
        if self.nc.isopen():
            self.nc.close()
