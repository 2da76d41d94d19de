"""The fluid on a GPU: ``DeviceFluid``, the interface of ``solver.lbm.fluid.Fluid`` with the
populations resident on the device.

The step is the CPU backend's, kernel by kernel (``kernels.py``): before a step, ``prepare``
fills the periodic y/z images (odd parity) and the bounce-back links; the fused stream-collide
runs one thread per fluid node; after an odd step the periodic images are folded back. The
tables that drive the kernels (per-parity offsets, link runs, periodic row copies, fluid nodes)
are built by a host ``Fluid`` of the same geometry (``self.host``), which also serves as the
staging buffer of initial states and checkpoints: its population array has the device array's
layout, so a checkpoint written by either backend is read by the other as it is
(:meth:`host_populations`, :meth:`load_populations`).

The host sees only what it asks for: moments at given nodes or on x-runs (the immersed
boundaries), the per-plane partials of the diagnostics summary, the wall momentum, second
moments and populations at given nodes, and the whole array at a checkpoint. An immersed-boundary
force (``step(force, runs)``) travels only on its x-runs: the node values are gathered on the
host, scattered into a device force field and cleared after the step.
"""
import math

import numpy as np
from numba import cuda

from . import kernels
from .. import cuda as backend
from ..lbm import lattice
from ..lbm.fluid import Fluid, PopulationState, expand_runs

#: threads per block of the one-dimensional kernels (fewer when fewer items)
THREADS = 128

#: on numba's simulator every thread of a launch is a Python thread (about 0.3-1.5 ms to start):
#: one thread per launch there. The kernels loop over their items with the grid's stride, so a
#: launch of any size covers them all; on a device the grid has a thread per item.
SIMULATED = backend.simulated()


def _blocks(n, threads=THREADS):
    return 1 if SIMULATED else max(1, math.ceil(n / threads))


def _threads(n, threads=THREADS):
    """Threads per block of a launch over n items (one on the simulator)."""
    return 1 if SIMULATED else max(1, min(threads, n))


def _rows(n):
    """Blocks along a grid's y or z axis over n rows (one on the simulator: the kernels stride)."""
    return 1 if SIMULATED else n


def _launch(n, threads=THREADS):
    """(blocks, threads) of a one-dimensional kernel over n items."""
    t = _threads(n, threads)
    return _blocks(n, t), t


class ResidentForce:
    """A node force already in the device fluid's own force field (``DeviceFluid._force``, its
    rows flagged in ``DeviceFluid._rows``), written there by ``solver.cuda.coupling.DeviceIBM``:
    ``DeviceFluid.step(RESIDENT)`` reads it as it is and leaves zeroing it to its writer."""

    def __repr__(self):
        return "RESIDENT"


#: the one :class:`ResidentForce`
RESIDENT = ResidentForce()


class DeviceFluid(PopulationState):
    """D3Q19 TRT lattice-Boltzmann fluid on a ``Geometry`` with a uniform body force, on the
    GPU (numba-cuda; numba's CUDA simulator where ``NUMBA_ENABLE_CUDASIM=1``).

    Same arguments and the same interface as ``solver.lbm.fluid.Fluid`` as the time loop and
    the immersed boundaries use it, except that the populations are not an attribute ``f``:
    :meth:`host_populations` returns them, :meth:`load_populations` sets them. ``block``:
    threads per block along x of the stream-collide kernel (at most nx are launched).
    """

    def __init__(self, geometry, rates, body_force=(0.0, 0.0, 0.0), dtype=np.float64, block=128):
        h = self.host = Fluid(geometry, rates, body_force, dtype)
        self.geometry, self.rates, self.dtype, self.body_force = h.geometry, h.rates, h.dtype, h.body_force
        self.shape, self.N, self.prm, self.wrap = h.shape, h.N, h.prm, h.wrap
        self.src_off, self.dst_off = h.src_off, h.dst_off
        self.parity = 0
        self.time = 0
        self._prepared = False
        self._k = kernels.for_dtype(self.dtype)
        NZ, NY, NX = self.shape
        geo = geometry
        dev = cuda.to_device
        self.d_f = dev(h.f)
        self._src = [dev(np.ascontiguousarray(o, dtype=np.int64)) for o in h.src_off]
        self._dst = [dev(np.ascontiguousarray(o, dtype=np.int64)) for o in h.dst_off]
        self._cx = dev(np.ascontiguousarray(lattice.c[:, 0]))
        self._c64 = dev(lattice.c.astype(np.float64))
        self._w = dev(lattice.w)
        self._opp = dev(lattice.opposite)
        self._prm = dev(h.prm)
        self._g = dev(np.ascontiguousarray(self.body_force, dtype=np.float64))
        self._solid = dev(geo.solid.ravel().astype(np.uint8))
        # bounce-back links, the host's runs expanded to single links
        q, d, s, n, corr = h.runs
        self._links = (dev(np.repeat(q, n)), dev(expand_runs(d, n)), dev(expand_runs(s, n)),
                       dev(np.repeat(corr, n)))
        self._corr64 = dev(np.repeat(h._runs_f64[4], n))
        self._nlinks = int(n.sum())
        fills, folds = h._planes
        self._planes = ([tuple(dev(a) for a in t) for t in fills], [tuple(dev(a) for a in t) for t in folds])
        # the immersed-boundary force: a dense device field, read on the flagged rows only
        self._force = None
        self._rows = dev(np.zeros(NZ * NY, dtype=np.uint8))
        self._bx = max(1, min(int(block), geo.nx))

    # -- tables of the host -----------------------------------------------------------------------
    @property
    def fluid_nodes(self):
        """Flat padded indices of all fluid nodes."""
        return self.host.fluid_nodes

    def pop_index(self, n):
        """Population index of slot 0 of field node(s) n (flat padded (z, y, x) index)."""
        return self.host.pop_index(n)

    @property
    def _read_wrap(self):
        """Periodic-x fold of pre-collision reads: only at odd parity (neighbour slots)."""
        return self.wrap if self.parity == 1 else 0

    def _run_nodes(self, row, x0, length):
        """Flat padded field nodes of x-runs (row, x0, length), runs concatenated; a run passes
        x = nx on at x = 1 when x is periodic."""
        NX = self.shape[2]
        geo = self.geometry
        x = expand_runs(x0, length)
        if geo.periodic[0]:
            x = np.where(x > geo.nx, x - geo.nx, x)
        return np.repeat(np.asarray(row, dtype=np.int64), np.asarray(length, dtype=np.int64)) * NX + x

    # -- the step -------------------------------------------------------------------------------
    def _copy_rows(self, planes):
        NX = self.shape[2]
        for slots, src, dst in planes:
            if slots.size:
                kernels.copy_rows[(_blocks(NX), _rows(slots.size)), _threads(NX)](self.d_f, NX, slots, src, dst)

    def prepare(self):
        """Fill the bounce-back and periodic values the next step reads (idempotent)."""
        if self._prepared:
            return
        if self.parity == 1:
            self._copy_rows(self._planes[0])
        if self._nlinks:
            kernels.fill_links[_launch(self._nlinks)](self.d_f, self.shape[2], *self._links, self._opp,
                                                               self.parity == 0)
        self._prepared = True

    def _upload_force(self, force, runs):
        """Scatter the host force's values on ``runs`` (every fluid node without runs) into the
        device field (``force`` the (3, N) field, or with ``runs = (row_first, x0, length, base)``
        the compact values of ``Fluid.step``); returns the device node list for
        :meth:`_clear_force`."""
        NZ, NY, NX = self.shape
        if runs is None:
            nodes = self.fluid_nodes
        else:
            row_first, x0, length = runs[:3]
            row = np.repeat(np.arange(NZ * NY, dtype=np.int64), np.diff(row_first))
            nodes = self._run_nodes(row, x0, length)
        if nodes.size == 0:
            return None
        if self._force is None:
            self._force = cuda.to_device(np.zeros(3 * self.N, dtype=self.dtype))
        if runs is not None and len(runs) == 4:  # compact: the slots of each run, in its order
            at = expand_runs(runs[3], length)
        else:
            at = nodes
        vals = np.ascontiguousarray(force.reshape(3, -1)[:, at], dtype=self.dtype)
        d_nodes = cuda.to_device(nodes)
        kernels.scatter_force[_launch(nodes.size)](self._force, self._rows, NX, d_nodes, cuda.to_device(vals))
        return d_nodes

    def resident_force(self):
        """The device force field (3 N values, the population dtype; zero off a forced step) that
        a :class:`ResidentForce` lives in, made on first use."""
        if self._force is None:
            self._force = cuda.to_device(np.zeros(3 * self.N, dtype=self.dtype))
        return self._force

    def step(self, force=None, runs=None):
        """Advance one time step. ``force``: optional host (3, N) field (flat or shaped) added to
        the uniform body force, in the population dtype; ``runs``: optional ``(row_first, x0,
        length)``, the x-runs where ``force`` may be non-zero (``Fluid.step``); only the values
        on them are sent to the device (without ``runs``: the values at every fluid node). With
        ``runs = (row_first, x0, length, base)`` ``force`` is compact (``Fluid.step``). ``force =
        RESIDENT``: the node force is already in the device field (``DeviceIBM``)."""
        self.prepare()
        NZ, NY, NX = self.shape
        geo = self.geometry
        p = self.parity
        wrap = self.wrap if p == 1 else 0
        resident = isinstance(force, ResidentForce)
        forced = self._upload_force(force, runs) if force is not None and not resident else None
        fld = self._force if (forced is not None or resident) else self._prm  # unread when no row is flagged
        grid = (_blocks(geo.nx, self._bx), _rows(geo.ny), _rows(geo.nz))
        block = (_threads(geo.nx, self._bx), 1, 1)
        self._k.stream_collide[grid, block](self.d_f, fld, self._rows, self._solid, self._src[p], self._dst[p], wrap,
                                            self._prm, NX, NY, geo.nx)
        if p == 1:
            self._copy_rows(self._planes[1])
        if forced is not None:
            kernels.clear_force[_launch(forced.size)](self._force, self._rows, NX, forced)
        self.parity = 1 - p
        self.time += 1
        self._prepared = False

    def synchronize(self):
        """Wait for the queued kernels (for timings)."""
        cuda.synchronize()

    # -- populations on the host ------------------------------------------------------------------
    def host_populations(self):
        """The population array (flat, the CPU backend's layout and dtype) copied to the host:
        what a checkpoint writes with ``parity`` and ``time``. The host buffer is reused: copy
        it to keep it past the next call."""
        self.d_f.copy_to_host(self.host.f)
        return self.host.f

    def load_populations(self, f, parity, time):
        """Set the population array (as :meth:`host_populations` or ``Fluid.host_populations``
        gave it), the parity and the step counter: a checkpoint of either backend."""
        self.host.f[:] = f
        self.d_f.copy_to_device(self.host.f)
        self.parity = int(parity)
        self.time = int(time)
        self._prepared = False

    def set_populations(self, nodes, f_full):
        """Set the pre-collision populations (full values, (19, n)) at ``nodes`` at parity 0."""
        if self.parity != 0:
            raise RuntimeError("set_populations needs an even step count (parity 0)")
        self.d_f.copy_to_host(self.host.f)
        self.host.set_populations(nodes, f_full)
        self.d_f.copy_to_device(self.host.f)
        self._prepared = True  # complete pre-collision populations (see Fluid.set_populations)

    def initialise(self, rho, u):
        """Equilibrium populations for density ``rho`` (n_fluid,) and velocity ``u`` (3, n_fluid)
        at the fluid nodes (order of ``fluid_nodes``); resets the step counter."""
        self.host.initialise(rho, u)
        self.d_f.copy_to_device(self.host.f)
        self.parity = 0
        self.time = 0
        self._prepared = True

    # -- observables --------------------------------------------------------------------------
    def _gather(self, kernel, nodes, out, *tables):
        self.prepare()
        nodes = np.ascontiguousarray(nodes, dtype=np.int64)
        if nodes.size == 0:
            return out
        d_out = cuda.to_device(out)
        kernel[_launch(nodes.size)](self.d_f, self._src[self.parity], self.shape[2], self._read_wrap,
                                             cuda.to_device(nodes), *tables, d_out)
        return d_out.copy_to_host()

    def moments_at(self, nodes):
        """Pre-collision density and momentum (without the F/2 shift) at flat padded ``nodes``."""
        out = self._gather(kernels.moments, nodes, np.zeros((np.size(nodes), 4)), self._c64)
        return out[:, 3].copy(), np.ascontiguousarray(out[:, :3].T)

    def moments_on_runs(self, row, x0, length, base, out):
        """Pre-collision density and momentum on x-runs of nodes (``Fluid.moments_on_runs``):
        ``out[base[r] + i] = (jx, jy, jz, rho)``, ``out`` (K, 4) float64."""
        nodes = self._run_nodes(row, x0, length)
        out[expand_runs(base, length)] = self._gather(kernels.moments, nodes, np.zeros((nodes.size, 4)), self._c64)

    def second_moments_at(self, nodes):
        """Pre-collision second moments of the deviations (xx, yy, zz, xy, xz, yz) at ``nodes``:
        (6, n) float64 (``Fluid.second_moments_at``)."""
        return self._gather(kernels.second_moments, nodes, np.zeros((6, np.size(nodes))), self._c64)

    def populations_at(self, nodes):
        """Pre-collision populations f_q (full, not deviations) at flat padded ``nodes``: (19, n)."""
        out = self._gather(kernels.gather_populations, nodes, np.zeros((lattice.Q, np.size(nodes)), dtype=self.dtype),
                           self._cx)
        return out.astype(float) + lattice.w[:, None]

    # the CPU backend's definitions, which only ask for moments
    velocity_at = Fluid.velocity_at
    fields = Fluid.fields
    run = Fluid.run

    def plane_partials(self):
        """Per interior z plane, (sum of rho, sum of ux, largest |u|^2, its flat padded node)
        over the fluid nodes with the uniform body force (``Fluid.plane_partials``): row
        partials on the device, reduced here in y order."""
        self.prepare()
        NZ, NY, NX = self.shape
        geo = self.geometry
        d_rows = cuda.to_device(np.zeros((NZ, NY, 4)))
        b, t = _launch(geo.ny)
        kernels.row_summary[(b, _rows(geo.nz)), t](self.d_f, self._src[self.parity], NX, NY, geo.nx, self._read_wrap,
                                                   self._solid, self._c64, self._g, d_rows)
        rows = d_rows.copy_to_host()[:, 1:NY - 1]
        part = np.zeros((NZ, 4))
        part[:, :2] = rows[:, :, :2].sum(axis=1)
        bad = ~np.isfinite(rows[:, :, 2])
        k = np.where(bad.any(axis=1), np.argmax(bad, axis=1), np.argmax(np.where(bad, -np.inf, rows[:, :, 2]), axis=1))
        z = np.arange(NZ)
        part[:, 2] = rows[z, k, 2]
        part[:, 3] = rows[z, k, 3]
        part[0] = part[-1] = 0.0
        return part

    def wall_momentum(self):
        """Momentum given to all solid surfaces in the coming step's bounce-back (momentum
        exchange), i.e. the force of the fluid on the walls (summed with atomics: the order,
        and so the round-off, is the scheduler's)."""
        self.prepare()
        out = cuda.to_device(np.zeros(3))
        if self._nlinks:
            q, d, s, _ = self._links
            kernels.link_momentum[_launch(self._nlinks)](self.d_f, self.shape[2], q, d, s, self._corr64,
                                                                  self._opp, self.parity == 0, self._c64, self._w, out)
        return out.copy_to_host()
