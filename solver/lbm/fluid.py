"""The fluid state and its time step (orchestration of the kernels in ``kernels.py``).

One array of populations streamed in place (AA pattern). Step n even: each node collides its own
populations and stores direction q in slot opposite[q]. Step n odd: each node pulls its populations
from the neighbours' swapped slots and pushes the collided ones to the neighbours. Before a step,
``prepare`` fills what the step reads and the lattice does not provide: bounce-back values at the
walls and periodic images. Between ``prepare`` and ``step`` the pre-collision moments can be read
(``moments_at``), which is where immersed-boundary forcing hooks in.
"""
import numpy as np
import numba

from . import kernels
from . import lattice
from .collision import Rates

_BLOCKS_PER_THREAD = 16


def _runs(dst, q, src, corr):
    """Group links into runs of consecutive destination and source indices (same q and corr)."""
    if dst.size == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, e, e, np.zeros(0)
    order = np.lexsort((dst, q))
    dst, q, src, corr = dst[order], q[order], src[order], corr[order]
    brk = np.ones(dst.size, dtype=bool)
    brk[1:] = (q[1:] != q[:-1]) | (dst[1:] != dst[:-1] + 1) | (src[1:] != src[:-1] + 1) | (corr[1:] != corr[:-1])
    starts = np.flatnonzero(brk)
    lens = np.diff(np.append(starts, dst.size))
    return q[starts], dst[starts], src[starts], lens.astype(np.int64), corr[starts]


#: fluid nodes per chunk of the initial equilibrium (bounds the temporaries to ~40 MB)
INIT_CHUNK = 1 << 18


def _flat(nodes):
    """Node indices as a contiguous int64 array (one compiled variant of the gathers)."""
    return np.ascontiguousarray(nodes, dtype=np.int64)


def expand_runs(start, length):
    """``start[r] + i`` for i < ``length[r]``, runs concatenated (int64)."""
    length = np.asarray(length, dtype=np.int64)
    total = int(length.sum())
    first = np.cumsum(length) - length
    return np.repeat(np.asarray(start, dtype=np.int64) - first, length) + np.arange(total, dtype=np.int64)


class PopulationState:
    """The checkpoint state of a fluid, the same on every backend: the populations in the AA
    layout (flat ``f[z][y][q][x]``, deviations from the weights, as ``host_populations`` hands
    them over), the ``parity`` of their placement and the step count ``time``. Needs
    ``host_populations`` and ``load_populations`` of the backend."""

    def get_state(self):
        """The arrays a checkpoint stores to restart the fluid (``f`` may be a reused buffer)."""
        return dict(f=self.host_populations(), parity=np.int64(self.parity), time=np.int64(self.time))

    def set_state(self, state):
        """Restore ``get_state``'s arrays (of either backend); ValueError if the populations do not
        fit this fluid's lattice and precision."""
        f = state["f"]
        n = lattice.Q * int(np.prod(self.geometry.shape))
        if f.shape != (n,) or f.dtype != np.dtype(self.dtype):
            raise ValueError(f"populations {f.dtype}{f.shape}, expected {np.dtype(self.dtype)}({n},)")
        self.load_populations(f, state["parity"], state["time"])


class Fluid(PopulationState):
    """D3Q19 TRT lattice-Boltzmann fluid on a ``Geometry`` with a uniform body force.

    ``dtype`` float32 or float64; populations are stored as deviations from their rest weights.
    """

    def __init__(self, geometry, rates: Rates, body_force=(0.0, 0.0, 0.0), dtype=np.float64):
        self.geometry = geometry
        self.rates = rates
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"precision = {self.dtype} is outside the allowed set: float32 | float64")
        self.body_force = np.array(body_force, dtype=float)
        NZ, NY, NX = self.shape = geometry.shape
        self.N = N = NZ * NY * NX
        # populations f[z, y, q, x]: the 19 slots of one row are contiguous (few memory streams)
        self.f = np.zeros(lattice.Q * N, dtype=self.dtype)
        self.parity = 0
        self.time = 0
        self._prepared = False
        self.prm = kernels.params(rates.s_plus, rates.s_minus, self.body_force, self.dtype)
        self._no_force = np.zeros(3, dtype=self.dtype)
        _e = np.zeros(0, dtype=np.int64)
        self._no_runs = (np.zeros(NZ * NY + 1, dtype=np.int64), _e, _e)  # no forced node
        self._rows_all = None
        seg = geometry.segments
        self.segs = np.ascontiguousarray(
            np.stack([seg[:, 0] * NY + seg[:, 1], seg[:, 2], seg[:, 3]], axis=1), dtype=np.int64)
        c = lattice.c
        Q = lattice.Q
        d = (c[:, 2] * NY + c[:, 1]) * Q * NX + c[:, 0]
        opp = lattice.opposite
        q = np.arange(Q)
        # where direction q is read from / written to, relative to slot 0 of the node, per parity
        self.src_off = [q * NX, opp * NX - d]
        self.dst_off = [opp * NX, q * NX + d]
        r = _runs(geometry.link_dst, geometry.link_q, geometry.link_src, geometry.link_corr)
        r = (r[0], self.pop_index(r[1]), self.pop_index(r[2]), r[3], r[4])
        self.runs = r[:4] + (r[4].astype(self.dtype),)
        self._runs_f64 = r[:4] + (r[4],)
        self._planes = self._plane_copies()
        self.cx = np.ascontiguousarray(c[:, 0])
        self.wrap = geometry.nx if geometry.periodic[0] else 0
        self._nodes = None

    def pop_index(self, n):
        """Population index of slot 0 of field node(s) n (flat padded (z, y, x) index)."""
        NX = self.shape[2]
        n = np.asarray(n, dtype=np.int64)
        return (n // NX) * (lattice.Q * NX) + n % NX

    # -- periodic images ------------------------------------------------------------------------
    def _plane_copies(self):
        """Row copies for periodic y and z: (pre-odd fills, post-odd folds) as kernel arguments.
        (Periodic x is wrapped inside the fluid kernel.)"""
        NZ, NY, NX = self.shape
        def cat(lst):
            return tuple(np.ascontiguousarray(np.concatenate([t[k] for t in lst]), dtype=np.int64) for k in range(3))

        all_fills, all_folds = [], []  # one kernel call per axis, y before z (edges and corners)
        for axis in (1, 2):
            if not self.geometry.periodic[axis]:
                continue
            fills, folds = [], []
            n = (NY if axis == 1 else NZ) - 2
            other = np.arange(NZ if axis == 1 else NY)
            row = (lambda plane: other * NY + plane) if axis == 1 else (lambda plane: plane * NY + other)
            for cval, (rd_src, rd_dst), (wr_src, wr_dst) in (
                (-1, (n, 0), (0, n)),        # odd step reads c = -1 slots at plane 0, writes them to 0
                (+1, (1, n + 1), (n + 1, 1)),  # and c = +1 slots at plane n+1
            ):
                for q in np.flatnonzero(lattice.c[:, axis] == cval):
                    fills.append((np.full(other.size, q), row(rd_src), row(rd_dst)))
                    folds.append((np.full(other.size, q), row(wr_src), row(wr_dst)))
            all_fills.append(cat(fills))
            all_folds.append(cat(folds))
        return all_fills, all_folds

    # -- the step -------------------------------------------------------------------------------
    def prepare(self):
        """Fill the bounce-back and periodic values the next step reads (idempotent)."""
        if self._prepared:
            return
        if self.parity == 1:
            for args in self._planes[0]:
                kernels.copy_rows(self.f, self.shape[2], *args)
        kernels.fill_links(self.f, self.shape[2], *self.runs, lattice.opposite, self.parity == 0)
        self._prepared = True

    def _all_rows(self):
        """Forced x-runs covering every node (one run of nx nodes per row): a dense force field."""
        if self._rows_all is None:
            NZ, NY, NX = self.shape
            nrows = NZ * NY
            self._rows_all = (np.arange(nrows + 1, dtype=np.int64), np.ones(nrows, dtype=np.int64),
                              np.full(nrows, NX - 2, dtype=np.int64))
        return self._rows_all

    def step(self, force=None, runs=None):
        """Advance one time step. ``force``: optional (3, N) field (flat or shaped) added to the
        uniform body force, in the population dtype. ``runs``: optional ``(row_first, x0, length)``,
        the x-runs where ``force`` may be non-zero (as ``IBM.forced_runs`` gives them): the runs
        of padded row r = z * NY + y are ``row_first[r]..row_first[r + 1] - 1``, run t covers
        ``length[t]`` nodes from padded x index ``x0[t]`` (1..nx) on, past x = nx on at x = 1 when
        x is periodic. ``force`` must be zero off the runs: per chunk of a row only the span from
        its first to its last forced node is read, and rows without runs not at all, which saves
        reading the whole field; without ``runs`` the field is read at every node. With
        ``runs = (row_first, x0, length, base)`` (``IBM.slot_runs``) ``force`` is compact
        instead: 3 K values, component k of slot s at k K + s, the nodes of run t on the slots
        ``base[t]..`` in the run's order (``IBM.node_force``)."""
        self.prepare()
        nblk = max(1, numba.get_num_threads() * _BLOCKS_PER_THREAD)
        p = self.parity
        wrap = self.wrap if p == 1 else 0  # only the odd step reaches across the boundary
        if force is None:
            force, runs = self._no_force, self._no_runs
        else:
            force = force.reshape(-1)
            if runs is None:
                runs = self._all_rows()
        compact = len(runs) == 4
        base = runs[3] if compact else self._no_runs[1]
        kernels.stream_collide(self.f, force, *runs[:3], base, compact, self.wrap, self.segs, self.shape[2],
                               self.src_off[p], self.dst_off[p], self.cx, wrap, self.prm, nblk,
                               64 // self.dtype.itemsize)
        if p == 1:
            for args in self._planes[1]:
                kernels.copy_rows(self.f, self.shape[2], *args)
        self.parity = 1 - p
        self.time += 1
        self._prepared = False

    def run(self, n):
        for _ in range(n):
            self.step()

    # -- observables --------------------------------------------------------------------------
    @property
    def fluid_nodes(self):
        """Flat padded indices of all fluid nodes."""
        if self._nodes is None:
            NZ, NY, NX = self.shape
            idx = np.arange(self.N).reshape(self.shape)
            self._nodes = np.ascontiguousarray(idx[~self.geometry.solid][...], dtype=np.int64)
            inner = np.zeros(self.shape, dtype=bool)
            inner[1:-1, 1:-1, 1:-1] = True
            self._nodes = np.ascontiguousarray(idx[inner & ~self.geometry.solid], dtype=np.int64)
        return self._nodes

    @property
    def _read_wrap(self):
        """Periodic-x fold of pre-collision reads: only at odd parity (neighbour slots)."""
        return self.wrap if self.parity == 1 else 0

    def moments_at(self, nodes):
        """Pre-collision density and momentum (without the F/2 shift) at flat padded ``nodes``."""
        self.prepare()
        rho = np.empty(nodes.size)
        j = np.empty((3, nodes.size))
        kernels.moments(self.f, self.src_off[self.parity], self.shape[2], self._read_wrap, _flat(nodes),
                        lattice.c.astype(float), rho, j)
        return rho, j

    def moments_on_runs(self, row, x0, length, base, out):
        """Pre-collision density and momentum (without the F/2 shift) on x-runs of nodes.

        Run r: ``length[r]`` nodes of the padded row ``row[r]`` (= z * NY + y) from padded x index
        ``x0[r]`` (1..nx) on, continuing at x = 1 after x = nx when x is periodic (a run must stay
        within the interior nodes 1..n of each axis). Writes ``out[base[r] + i] = (jx, jy, jz,
        rho)`` (``out`` (K, 4) float64). Reads each run's 19 population rows contiguously (the
        layout f[z][y][q][x]), which is what makes it cheaper per node than ``moments_at``.
        """
        self.prepare()
        nx_per = self.geometry.nx if self.geometry.periodic[0] else 0
        nblk = max(1, min(row.size, numba.get_num_threads() * _BLOCKS_PER_THREAD))
        kernels.moments_runs(self.f, self.src_off[self.parity], self.shape[2], self._read_wrap, nx_per,
                             row, x0, length, base, nblk, out)

    def populations_at(self, nodes):
        """Pre-collision populations f_q (full, not deviations) at flat padded ``nodes``: (19, n)."""
        self.prepare()
        out = np.empty((lattice.Q, nodes.size), dtype=self.dtype)
        kernels.gather_populations(self.f, self.src_off[self.parity], self.shape[2], self._read_wrap, _flat(nodes), out)
        return out.astype(float) + lattice.w[:, None]

    def set_populations(self, nodes, f_full):
        """Set the pre-collision populations (full values, (19, n)) at ``nodes`` at parity 0."""
        if self.parity != 0:
            raise RuntimeError("set_populations needs an even step count (parity 0)")
        g = np.asarray(f_full, dtype=float) - lattice.w[:, None]
        p = self.pop_index(nodes)
        NX = self.shape[2]
        for q in range(lattice.Q):
            self.f[p + q * NX] = g[q]
        # these are the complete pre-collision populations: the boundary fill must not replace
        # the incoming ones at the walls
        self._prepared = True

    def initialise(self, rho, u):
        """Equilibrium populations for density ``rho`` (n_fluid,) and velocity ``u`` (3, n_fluid)
        at the fluid nodes (order of ``fluid_nodes``); resets the step counter."""
        self.f[:] = 0.0
        self.parity = 0
        self.time = 0
        nodes = self.fluid_nodes
        for s in range(0, nodes.size, INIT_CHUNK):  # in chunks: the (19, n) float64 temporaries stay small
            sl = slice(s, s + INIT_CHUNK)
            self.set_populations(nodes[sl], lattice.equilibrium(rho[sl], u[:, sl]))

    def velocity_at(self, nodes, force=None):
        """u = (j + F/2)/rho (Guo) at ``nodes``; ``force`` the total force there (3, n) or None
        (uniform body force)."""
        rho, j = self.moments_at(nodes)
        F = self.body_force[:, None] if force is None else force
        return rho, (j + 0.5 * F) / rho

    def fields(self):
        """Density (nz, ny, nx) and velocity (3, nz, ny, nx) on fluid nodes (NaN in solids),
        for uniform body forcing."""
        nodes = self.fluid_nodes
        rho, u = self.velocity_at(nodes)
        R = np.full(self.N, np.nan)
        U = np.full((3, self.N), np.nan)
        R[nodes] = rho
        U[:, nodes] = u
        sl = (slice(1, -1),) * 3
        return R.reshape(self.shape)[sl], U.reshape((3,) + self.shape)[(slice(None),) + sl]

    def second_moments_at(self, nodes):
        """Pre-collision second moments of the deviations, sum_q c_qa c_qb f_q (xx, yy, zz, xy,
        xz, yz), at flat padded ``nodes``: (6, n) float64 (the rest part cs^2 delta_ab is not
        included)."""
        self.prepare()
        M = np.empty((6, nodes.size))
        kernels.second_moments(self.f, self.src_off[self.parity], self.shape[2], self._read_wrap, _flat(nodes),
                               lattice.c.astype(float), M)
        return M

    def plane_partials(self):
        """Per z plane of the padded field (interior planes 1..NZ - 2 filled, the ghost planes
        zero), (sum of rho, sum of ux, largest |u|^2, its flat padded node) over the fluid nodes,
        with the Guo velocity of the uniform body force (``kernels.field_summary``): what
        ``diagnostics.summary`` reduces."""
        self.prepare()
        NZ, NY, NX = self.shape
        geo = self.geometry
        part = np.zeros((NZ, 4))
        kernels.field_summary(self.f, self.src_off[self.parity], NX, NY, NZ, geo.nx, self._read_wrap,
                              geo.solid.ravel(), np.ascontiguousarray(self.body_force, dtype=np.float64), part)
        return part

    # -- the population array (checkpoints) -----------------------------------------------------
    def host_populations(self):
        """The population array (flat, layout f[z][y][q][x], deviations from the weights): what a
        checkpoint writes with ``parity`` and ``time`` (the array itself on this backend)."""
        return self.f

    def load_populations(self, f, parity, time):
        """Set the population array, the parity and the step counter (a checkpoint of either
        backend: ``solver.cuda.fluid.DeviceFluid`` keeps the same layout)."""
        self.f[:] = f
        self.parity = int(parity)
        self.time = int(time)
        self._prepared = False

    def wall_momentum(self):
        """Momentum given to all solid surfaces in the coming step's bounce-back (momentum
        exchange), i.e. the force of the fluid on the walls."""
        self.prepare()
        q, d, s, n, k = self._runs_f64
        return kernels.link_momentum(self.f, self.shape[2], q, d, s, n, k, lattice.opposite,
                                     self.parity == 0, lattice.c.astype(float), lattice.w)
