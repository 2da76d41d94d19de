"""Immersed-boundary forcing of rigid spheres on the lattice: the ``IBM`` object, which runs the
multi-direct forcing of every step, couples it implicitly to the rigid-body motion and returns
the hydrodynamic loads per sphere.

Where the parts live (one job per module):

* ``settings.py``: allowed values and defaults, ``IBMError``;
* ``markers.py``: marker count, placement and volume (Uhlmann's rule, Fibonacci sphere);
* ``delta.py``: the delta kernels (Roma 3-point, Peskin 4-point), stencils, plain interpolation
  and spreading;
* ``clusters.py``: clusters of spheres that share no stencil node and no inner cell (on
  ``solver.particles.neighbours.pair_list``);
* ``footprints.py``: the spheres' boxes and footprints, their x-runs and slots, the node state
  and the node force on the runs;
* ``setup.py``: per sphere and step, the inner cells' volume fractions and momentum, the box,
  the markers' stencils and the share of their spread force outside the spheres;
* ``forcing.py``: the interpolation and spreading passes; clusters too large for one worker in
  parallel phases (z-slabs owned by the workers, owner-computes spreading), the others cluster
  by cluster;
* ``bodies.py``: the 6x6 body systems of the implicit coupling and the load increments;
* ``state.py``: the NamedTuples that group the arrays of each stage.

The arithmetic is checked to round-off against golden outputs of the implementation the x-run
layout replaced (tests/ibm/test_ibm.py, tests/ibm/data/ibm_golden.npz). Small problems (fewer
than ``IBM.SERIAL_MARKERS`` markers) run on one thread.

Hydrodynamic loads and the inner fluid
--------------------------------------
Action = -reaction: markers of sphere i push the fluid with ``sum_m F_m dV``, so the marker part
of the load is ``F_ibm,i = -sum_m F_m dV`` and ``T_ibm,i = -sum_m (X_m - r_i) x F_m dV`` (about the
sphere centre). The IBM also pushes the fluid inside the shell, which is not part of the outer
flow. ``inner="lattice"`` (default; the approach of Kempe & Froehlich 2012 and Breugem 2012) takes
the momentum of that fluid from the lattice, ``P_i = sum_x alpha_i(x) m(x)`` and
``L_i = sum_x alpha_i(x) (x - r_i) x m(x)``, where ``alpha_i(x)`` is the fraction of the cell
around node x inside the sphere of radius ``a_input`` (level-set formula of Kempe & Froehlich over
the 8 cell corners) and ``m = j + F_total`` is the node momentum after this step's forcing and
collision. With dt = 1,

    F_h,i = F_ibm,i + (P_i^n - P_i^{n-1}),     T_h,i = T_ibm,i + (L_i^n - L_i^{n-1}).

Equivalently, the sphere feels the IBM force spread outside its surface plus the momentum that
reaches its inner cells through the lattice. Nothing assumes that the inner fluid moves rigidly
(the rigid alternative of Uhlmann 2005 goes unstable near rho_s / rho_f = 1.2). The moment-about-
a-moving-point term v_i x P_i is left out (it vanishes when the inner fluid moves with the
sphere). On the first call, or after ``reset``, the previous momenta are taken as this step's
momenta before forcing. ``inner="none"`` drops the correction (fixed spheres at steady state).

``inner="rigid"`` (Uhlmann 2005; Breugem 2012, eq. 11) assumes instead that the fluid inside each
sphere (radius ``a_input``, density 1) moves with it: no inner cells, no level set, every marker's
spread force counts on the body (beta = 1), and

    F_h,i = F_ibm,i + m_f (v_i^{n+1} - v_i^n),     T_h,i = T_ibm,i + I_f (omega^{n+1} - omega^n),

m_f = 4 pi a_input^3 / 3 and I_f = 2 m_f a_input^2 / 5 per sphere (v_i the velocity of the
sphere's centre). With the implicit coupling that is the body solve of an agglomerate of mass
m - M_f and inertia I - I_f (its inner fluid's mass and inertia tensor taken off): the markers are
driven to the end-of-step velocities of that lighter body under F_ibm + F_other, and the loads
returned add the inner fluid's part, so that ``rigid.Agglomerates.advance`` with the true mass and
inertia reaches ``v_end`` and ``L_end``. The bookkeeping identity below holds with P_i = m_f v_i.
The lighter body needs m > M_f; the case requires rho_s / rho_f >= 1.2
(``settings.RIGID_MIN_DENSITY_RATIO``), where the approximation is known to stay stable
(Uhlmann 2005); with prescribed motion the inner part is m_f (v^n - v^{n-1}) of the prescribed
velocities (zero on the first call). It skips the inner cells' work: what the speed-against-error
study weighs against its error.

With a uniform body force on every node (the channel's pressure gradient) the IBM holds the inner
fluid against it, so the particle receives the pressure-gradient force g V_p, and a sphere held
fixed in a periodic box feels exactly rho g L^3 at steady state (Ladd's calibration).

Bookkeeping identity (tested): with ``j`` the pre-collision fluid momentum summed over all nodes,
``sum j^n + sum_a m_a v_a^n - sum_i P_i^{n-1}`` grows by exactly the applied forces each step.

:meth:`IBM.forces_for` couples the forcing implicitly to free agglomerates (``bodies.py``);
:meth:`IBM.forces` drives the markers with prescribed velocities (spheres held fixed or moved
kinematically).

Use, per time step::

    fl.prepare()
    F_o, T_o = agg.loads(F_other_spheres, T_other_spheres)  # contacts, lubrication, ...
    Fh, Th = ibm.forces_for(agg, F_o, T_o)                  # (nsph, 3) each
    F, T = agg.loads(Fh, Th)
    agg.advance(F + F_o, T + T_o, 1.0)
    fl.step(ibm.node_force, ibm.slot_runs)                  # the node force read along the runs
    ibm.clear()
"""
import math
import time

import numba
import numpy as np

from ..lbm.fluid import expand_runs
from ..particles.neighbours import pair_list
from .clusters import clusters
from .delta import delta_1d, interpolate, spread, stencils
from .footprints import fill_boxes, footprints, merge_runs, node_force, node_state
from .forcing import forcing, plan_owners
from .markers import fibonacci_sphere, marker_count, marker_volume
from .settings import (HALF_DIAG, INNER, KERNEL_DEFAULT, KERNEL_WIDTH, KERNELS, N_ITER_DEFAULT,
                       RETRACTION_DEFAULT, ForcingSettings, IBMError, kernel_id)
from .state import (Bodies, ClusterQueue, Footprint, InnerCells, InnerFluid, Loads, MarkerSet, Nodes, Owners,
                    Params, PassSums, Runs, Scratch, Spheres)

__all__ = ["IBM", "IBMError", "KERNELS", "KERNEL_WIDTH", "KERNEL_DEFAULT", "INNER", "N_ITER_DEFAULT",
           "RETRACTION_DEFAULT", "HALF_DIAG", "marker_count", "fibonacci_sphere", "marker_volume", "delta_1d",
           "stencils", "interpolate", "spread"]

_E1 = np.zeros(1)
_E2 = np.zeros((1, 3))
_E3 = np.zeros((1, 3, 3))
_EI = np.zeros(1, dtype=np.int64)


class IBM:
    """Direct-forcing immersed boundaries of equal spheres on a ``Fluid``.

    ``a_input``: input radius (lattice units; from ``calibration.input_radius`` for a wanted
    hydrodynamic radius), ``forcing``: the ``settings.ForcingSettings`` (checked there): the delta
    kernel ('roma3' | 'peskin4'), ``n_iter`` multi-direct forcing passes (>= 1), ``retraction``
    (the marker shell sits at ``a_input - retraction``) and ``warm_start`` (start each step's
    forcing from the previous step's marker forces, see forcing.py); ``inner``: 'lattice' |
    'rigid' | 'none' (module docstring), ``measure_slip``: one more interpolation
    per step for the marker slip after the last pass (otherwise ``slip`` is the slip the last pass
    corrected, an upper bound). With no spheres nothing is computed and ``force`` is None.

    After :meth:`forces` / :meth:`forces_for`: ``node_force`` and ``slot_runs`` (the node force
    on the slots and its runs, for ``Fluid.step(ibm.node_force, ibm.slot_runs)``; None when no
    node is forced), ``force`` (the same as a (3, N) field, built when asked for), the parts of the loads per sphere
    ``F_ibm``, ``T_ibm`` (markers) and ``F_inner``, ``T_inner`` (inner fluid), (nsph, 3) (None
    before the first call), ``total_force`` (the force on the fluid, (3,)), the
    inner-fluid momenta ``P_inner``, ``L_inner``, marker positions ``X`` (M, 3), marker forces per
    unit volume ``Fm`` (M, 3), the final marker slip ``slip`` (M,), and, after an implicit
    :meth:`forces_for`, the end-of-step velocities the markers were driven to, ``v_end`` and
    ``omega_end`` (N, 3), and the angular momentum ``L_end`` (N, 3) that goes with them
    (``omega_end`` uses this step's orientation; advancing gives ``L_end`` exactly).
    ``Fm`` and ``slip`` are work buffers: valid until the call after next. ``n_clusters``: the
    number of independent clusters of spheres of the last call, ``n_inner_cells``: the number of
    its spheres' inner cells (cells with a non-zero inner fraction). ``timing``: set to a dict to
    collect the wall time of each stage of the step (seconds, accumulated under its name; for
    benchmarks).
    """

    def __init__(self, fluid, a_input, forcing=None, inner="lattice", measure_slip=False):
        f = ForcingSettings() if forcing is None else forcing
        self.fluid = fluid
        self.measure_slip = bool(measure_slip)
        self._buf = {}
        self.warm_start = f.warm_start
        self._Fm_prev = None
        self.kid = kernel_id(f.kernel)
        if not (a_input > 0 and math.isfinite(a_input)):
            raise IBMError(f"ibm.a_input = {a_input!r} is outside the allowed range (0, inf)")
        if not f.retraction < a_input:
            raise IBMError(f"ibm.retraction = {f.retraction!r} is outside the allowed range [0, a_input)")
        if inner not in INNER:
            raise IBMError(f"ibm.inner = {inner!r} is outside the allowed set: {' | '.join(INNER)}")
        self.forcing = f
        self.kernel = f.kernel
        self.S1 = KERNEL_WIDTH[f.kernel]
        self.a_input = float(a_input)
        self.n_iter = f.n_iter
        self.retraction = f.retraction
        self.inner = inner
        self.r_marker = self.a_input - self.retraction
        self.n_markers = marker_count(self.r_marker)
        self.dV = marker_volume(self.r_marker, self.n_markers)
        self.offsets = np.ascontiguousarray(self.r_marker * fibonacci_sphere(self.n_markers))
        geo = fluid.geometry
        self._dims = np.array([geo.nx, geo.ny, geo.nz], dtype=np.int64)
        self._per = np.array([1 if p else 0 for p in geo.periodic], dtype=np.int64)
        self._dims_f = self._dims.astype(np.float64)  # as the other callers of pair_list pass them
        self._solid = np.ascontiguousarray(geo.solid.ravel())
        # footprint of a sphere: stencil nodes of its markers (within hw of the shell along every
        # axis) and its inner cells (within R + half a cell diagonal of the centre)
        self._hw = 0.5 * self.S1
        self._R_in = self.a_input + HALF_DIAG if inner == "lattice" else 0.0
        self._ext = max(self.r_marker + self._hw, self._R_in) + 1e-6
        self._B = int(math.floor(2.0 * self._ext)) + 2
        # reach of a marker's stencil into another sphere's inner cells
        self._cut_m = self._R_in + self._hw * math.sqrt(3.0) + 1e-6
        self._cut_nb = self.r_marker + self._cut_m
        # spheres closer than this may share stencil nodes (or reach each other's inner cells)
        self._cut_cl = max(2.0 * (self.r_marker + self._hw * math.sqrt(3.0)), self._cut_nb) + 1e-6
        self._all_images = any(p and n < 2.0 * self._cut_cl + 1.0
                               for p, n in zip(geo.periodic, (geo.nx, geo.ny, geo.nz)))
        # thread-private boxes of the per-sphere setup
        nthr = numba.config.NUMBA_NUM_THREADS
        B3 = self._B ** 3
        self._scratch4 = np.zeros((nthr, 4 * B3))
        # most cells of a box with a non-zero inner fraction: their centres lie within R_in of the
        # sphere's centre, so their unit cubes within R_in + HALF_DIAG
        self._cap = min(B3, int(4.0 / 3.0 * math.pi * (self._R_in + HALF_DIAG) ** 3) + 1) if inner == "lattice" else 1
        self._field = None  # the node force as a dense (3, N) field (built when ``force`` is asked for)
        self._node_force = None  # the node force on the slots (3 K values, fluid dtype)
        self._field_now = False  # whether _field holds this step's node force
        self._fm_flip = False  # which of the two marker-force buffers the next step writes
        self.n_clusters = self.n_inner_cells = 0
        self._runs = None  # x-runs of the nodes forced in the last call (state.Runs)
        self.F_ibm = self.T_ibm = self.F_inner = self.T_inner = None
        self._centres = np.zeros((0, 3))
        self.P_inner = self.L_inner = None
        self.v_end = self.omega_end = None
        self._prescribed_prev = None  # the last prescribed velocities (inner = 'rigid')
        self.timing = None

    @property
    def node_force(self):
        """The node force of the current step on the slots (3 K values in the fluid dtype:
        component k of slot s at k K + s), for ``Fluid.step(ibm.node_force, ibm.slot_runs)``, or
        None if no node is forced."""
        return self._node_force if self._runs is not None else None

    @property
    def slot_runs(self):
        """The x-runs of the forced nodes with their slots, ``(row_first, x0, length, base)``
        (``Fluid.step``), or None if no node is forced."""
        if self._runs is None:
            return None
        return self._runs.row_first, self._runs.x0, self._runs.length, self._runs.base

    @property
    def force(self):
        """The node force of the current step as a (3, N) field (zero off the forced runs; built
        on first use in a step: for tests and diagnostics, ``Fluid.step`` reads
        :attr:`node_force`), or None if no node is forced."""
        if self._runs is None:
            return None
        if self._field is None or not self._field_now:
            fl = self.fluid
            if self._field is None:
                self._field = np.zeros((3, fl.N), dtype=fl.dtype)
            else:
                self._field[:] = 0.0
            r = self._runs
            x = expand_runs(r.x0, r.length)
            geo = fl.geometry
            if geo.periodic[0]:
                x = np.where(x > geo.nx, x - geo.nx, x)
            nodes = np.repeat(r.row, r.length) * fl.shape[2] + x
            K = self._node_force.size // 3
            self._field[:, nodes] = self._node_force.reshape(3, K)[:, expand_runs(r.base, r.length)]
            self._field_now = True
        return self._field

    @property
    def forced_runs(self):
        """The x-runs of the nodes where ``force`` may be non-zero, per row, for
        ``Fluid.step(force, runs)``: ``(row_first, x0, length)`` (see there), or None if empty."""
        if self._runs is None:
            return None
        return self._runs.row_first, self._runs.x0, self._runs.length

    @property
    def total_force(self):
        """The total force (3,) the immersed boundary exerted on the fluid in the last step
        (lattice units): minus the marker part of the loads summed over the spheres,
        ``-sum_i F_ibm,i = sum_m F_m dV``, which is also the sum of ``force`` over the nodes (up
        to round-off). Zero before the first step and without spheres. A new array."""
        if self.F_ibm is None:
            return np.zeros(3)
        return -self.F_ibm.sum(axis=0)

    @property
    def X(self):
        """Marker positions (M, 3) of the last call."""
        return self.markers(self._centres)

    def reset(self):
        """Forget the last step (inner-fluid momenta, warm-start marker forces): for a restart or a
        new scene."""
        self.P_inner = self.L_inner = None
        self._Fm_prev = None
        self._prescribed_prev = None

    def get_state(self):
        """What the next step needs from this one (for checkpoints): a dict of arrays or None."""
        pv, pw = self._prescribed_prev if self._prescribed_prev is not None else (None, None)
        return dict(Fm_prev=self._Fm_prev, P_inner=self.P_inner, L_inner=self.L_inner, prescribed_v=pv,
                    prescribed_w=pw)

    def set_state(self, state):
        """Restore :meth:`get_state` (a checkpoint)."""
        def cp(x):
            return None if x is None else np.array(x, dtype=np.float64)

        self._Fm_prev = cp(state.get("Fm_prev"))
        self.P_inner = cp(state.get("P_inner"))
        self.L_inner = cp(state.get("L_inner"))
        pv, pw = cp(state.get("prescribed_v")), cp(state.get("prescribed_w"))
        self._prescribed_prev = (pv, pw) if pv is not None and pw is not None else None

    def _work(self, name, n, tail=(), dtype=np.float64):
        """A work array of n rows kept between steps (a view of a buffer that only grows;
        contents undefined)."""
        b = self._buf.get(name)
        if b is None or b.shape[0] < n or b.shape[1:] != tuple(tail) or b.dtype != dtype:
            cap = max(n, int(1.25 * b.shape[0]) if b is not None and b.shape[1:] == tuple(tail) else n)
            b = self._buf[name] = np.empty((cap,) + tuple(tail), dtype=dtype)
        return b[:n]

    def markers(self, centres):
        """Marker positions (nsph * N_L, 3) of spheres at ``centres`` (unwrapped)."""
        c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
        return (c[:, None, :] + self.offsets[None, :, :]).reshape(-1, 3)

    # -- the two entry points -------------------------------------------------------------------
    def forces(self, centres, velocities, omegas):
        """Prescribed motion: markers driven to ``v_i + omega_i x (X_m - r_i)``.

        ``centres``, ``velocities`` (of the centres), ``omegas``: (nsph, 3). For spheres held
        fixed or moved kinematically. Call between ``fluid.prepare()`` and
        ``fluid.step(ibm.force)``, once per step; then ``clear()``. Returns ``(F, T)``, (nsph, 3):
        hydrodynamic force and torque about the sphere centres, inner-fluid part included.
        """
        c = np.ascontiguousarray(np.asarray(centres, dtype=np.float64).reshape(-1, 3))
        n = c.shape[0]
        v = np.ascontiguousarray(np.asarray(velocities, dtype=np.float64).reshape(n, 3))
        w = np.ascontiguousarray(np.asarray(omegas, dtype=np.float64).reshape(n, 3))
        F, T = self._compute(c, v, w, None)
        if self.inner == "rigid" and n:
            mf, jf = self._inner_mass()
            prev = self._prescribed_prev
            dv, dw = (v - prev[0], w - prev[1]) if prev is not None and prev[0].shape == v.shape else (0.0 * v, 0.0 * w)
            self.F_inner, self.T_inner = mf * dv, jf * dw
            self.P_inner, self.L_inner = mf * v, jf * w
            self._prescribed_prev = (v.copy(), w.copy())
            F, T = F + self.F_inner, T + self.T_inner
        return F, T

    def forces_for(self, agg, F_other=None, T_other=None, implicit=True):
        """Free agglomerates (``rigid.Agglomerates``, ``update_spheres`` done): implicit coupling.

        The markers are driven to the velocities the agglomerates will have at the end of the
        step, ``v + (F_h + F_other)/m`` and ``I^-1 (L + T_h + T_other)`` (orientation of this
        step), solved together with the IBM forces, so that the stiff exchange of momentum
        between a sphere and the fluid in its kernel shell is stable. ``F_other``, ``T_other``
        (N, 3): the other loads on each agglomerate this step (about its centre of mass), or None;
        loads not given here are simply lagged. Returns the hydrodynamic loads per sphere
        ``(F, T)`` (nsph, 3); with ``agg.advance(*agg.loads(F, T) + others, 1.0)`` the
        agglomerates reach ``v_end``, ``omega_end``. ``implicit=False``: explicit coupling
        (markers follow the current velocities; unstable for light or small spheres).
        """
        if not implicit:
            return self.forces(agg.r, agg.vs, agg.omega[agg.agg])
        N = agg.n
        mass = np.ascontiguousarray(agg.m, dtype=np.float64)
        Iw_true = Iw = np.ascontiguousarray(agg.inertia_world())
        Iinv = np.ascontiguousarray(np.linalg.inv(Iw))
        va = np.array(agg.v, dtype=np.float64)
        w0 = np.einsum("aij,aj->ai", Iinv, agg.L)
        if self.inner == "rigid":  # the body less its inner fluid
            mass, Iw = self._lighter_bodies(agg, mass, Iw)
            Iinv = np.ascontiguousarray(np.linalg.inv(Iw))
        if F_other is not None:
            va += np.asarray(F_other, dtype=np.float64).reshape(N, 3) / mass[:, None]
        if self.inner == "rigid":
            wa = w0 + (0.0 if T_other is None else
                       np.einsum("aij,aj->ai", Iinv, np.asarray(T_other, dtype=np.float64).reshape(N, 3)))
        else:
            Lp = np.array(agg.L, dtype=np.float64)
            if T_other is not None:
                Lp += np.asarray(T_other, dtype=np.float64).reshape(N, 3)
            wa = np.einsum("aij,aj->ai", Iinv, Lp)
        rig = (np.ascontiguousarray(agg.agg, dtype=np.int64), np.ascontiguousarray(agg.arm), mass,
               Iw, Iinv, np.ascontiguousarray(va), np.ascontiguousarray(wa),
               np.ascontiguousarray(agg.first, dtype=np.int64), np.ascontiguousarray(agg.order, dtype=np.int64))
        c = np.ascontiguousarray(agg.r, dtype=np.float64)
        F, T = self._compute(c, _E2, _E2, rig)
        if self.inner == "rigid" and c.shape[0]:
            F, T = self._rigid_inner_loads(agg, F, T, np.asarray(agg.v, dtype=np.float64), w0)
            self.L_end = np.einsum("aij,aj->ai", Iw_true, self.omega_end)
        return F, T

    def _inner_mass(self):
        """Mass and moment of inertia about its centre of the fluid inside one sphere (inner =
        'rigid'): a sphere of radius a_input and density 1."""
        m = 4.0 / 3.0 * math.pi * self.a_input ** 3
        return m, 0.4 * m * self.a_input ** 2

    def _lighter_bodies(self, agg, mass, Iw):
        """The agglomerates' mass and world inertia less those of their inner fluid (inner =
        'rigid'); IBMError unless positive (rho_s / rho_f too close to 1 for the rigid inner
        fluid)."""
        mf, jf = self._inner_mass()
        arm = np.asarray(agg.arm, dtype=np.float64)
        n_of = np.bincount(agg.agg, minlength=agg.n).astype(np.float64)
        r2 = np.einsum("ij,ij->i", arm, arm)
        If_sph = (jf + mf * r2)[:, None, None] * np.eye(3) - mf * np.einsum("ij,ik->ijk", arm, arm)
        If = np.zeros((agg.n, 3, 3))
        np.add.at(If, agg.agg, If_sph)
        m_eff = mass - mf * n_of
        I_eff = Iw - If
        if np.any(m_eff <= 0.0) or np.any(np.linalg.eigvalsh(I_eff) <= 0.0):
            raise IBMError("ibm.inner = 'rigid' needs agglomerates heavier than the fluid they enclose "
                           f"(mass {mass.min():.4g} against {mf * n_of.max():.4g} of inner fluid): "
                           "use inner = 'lattice' at this density ratio")
        return np.ascontiguousarray(m_eff), np.ascontiguousarray(I_eff)

    def _rigid_inner_loads(self, agg, F, T, v0, w0):
        """The loads with the rigid inner fluid's part added (inner = 'rigid'): per sphere
        m_f (dv + dw x arm) and I_f dw, dv and dw the change of its agglomerate's velocities
        over the step (``v_end``, ``omega_end`` against ``v0``, ``w0``)."""
        mf, jf = self._inner_mass()
        dv = (self.v_end - v0)[agg.agg]
        dw = (self.omega_end - w0)[agg.agg]
        Fi = mf * (dv + np.cross(dw, agg.arm))
        Ti = jf * dw
        self.F_inner, self.T_inner = Fi, Ti
        vs_end = self.v_end[agg.agg] + np.cross(self.omega_end[agg.agg], agg.arm)
        self.P_inner, self.L_inner = mf * vs_end, jf * self.omega_end[agg.agg]
        return F + Fi, T + Ti

    # -- the work ---------------------------------------------------------------------------------
    def _tick(self, name, t0):
        t = time.perf_counter()
        if self.timing is not None:
            self.timing[name] = self.timing.get(name, 0.0) + t - t0
        return t

    #: below this many markers a step runs on one thread (the parallel regions would cost more
    #: than they save)
    SERIAL_MARKERS = 4096

    def _compute(self, c, v, w, rig):
        nthr = numba.get_num_threads()
        if nthr > 1 and c.shape[0] * self.n_markers < self.SERIAL_MARKERS:
            numba.set_num_threads(1)
            try:
                return self._compute_on(c, v, w, rig)
            finally:
                numba.set_num_threads(nthr)
        return self._compute_on(c, v, w, rig)

    def _compute_on(self, c, v, w, rig):
        """One step's forcing on spheres at ``c``: prescribed motion (v, w) or, with ``rig``
        (the agglomerates' arrays of :meth:`forces_for`), implicit coupling."""
        if self._runs is not None:
            self.clear()
        nsph = c.shape[0]
        self._centres = c
        if nsph == 0:
            return self._no_spheres(rig)
        t0 = time.perf_counter()
        fl = self.fluid
        fl.prepare()
        implicit = rig is not None
        bodies = self._bodies(rig)
        # 1. clusters of spheres that share no stencil node with the others
        cl_first, cl_sph, cl_of = self._clusters(c, bodies, implicit)
        ncl = cl_first.size - 1
        t0 = self._tick("clusters", t0)
        # 2. footprints, x-runs (slots numbered cluster by cluster), box -> slot maps
        fp, runs, K = self._footprints(c, cl_of, ncl)
        t0 = self._tick("runs", t0)
        # 3. moments on the runs, node velocities
        nodes = self._nodes(runs, K)
        t0 = self._tick("moments", t0)
        # 4. the forcing: the large clusters in parallel phases, the others cluster by cluster
        mk, warm = self._marker_set(nsph * self.n_markers)
        cells = InnerCells(self._work("cell_n", nsph, (), np.int64), self._work("cell_k", nsph, (self._cap,), np.int32),
                           self._work("cell_d", nsph, (self._cap,), np.int32), self._work("cell_a", nsph, (self._cap,)))
        inn, have_prev = self._inner_fluid(nsph)
        loads = Loads(*(np.zeros((nsph, 3)) for _ in range(6)))
        ps = PassSums(np.zeros((nsph, 6)), np.zeros((nsph, 10)), np.zeros((nsph, 6)), np.zeros((nsph, 6)))
        prm = Params(self.kid, self.a_input, self.inner == "lattice", self.dV, self.n_iter, warm, implicit,
                     have_prev, self.measure_slip)
        t0 = self._tick("setup", t0)
        nwork = max(1, numba.get_num_threads())
        queue, big = self._share_out(cl_first, cl_sph, nwork)
        if self._body_key is not None and big.size:  # body by body, as the clusters (``_clusters``)
            big = np.ascontiguousarray(big[np.lexsort((big, self._body_key[big]))])
        ow, nunit = self._owners(c, fp, nwork, bodies, implicit, big)
        forcing(nwork, queue, ow, nunit, Spheres(c, v, w), fp, nodes, prm, Scratch(self._scratch4), cells, mk, inn,
                bodies, ps, loads)
        self.n_inner_cells = int(cells.n.sum())
        t0 = self._tick("forcing", t0)
        # 5. the node force, loads and inner momenta after forcing (for the next step)
        self._finish(runs, nodes, mk, inn, bodies, loads, implicit, ncl)
        self._tick("finish", t0)
        return loads.F, loads.T

    def _no_spheres(self, rig):
        """The outputs of a step without spheres."""
        z = np.zeros((0, 3))
        self.F_ibm, self.T_ibm, self.F_inner, self.T_inner = z, z.copy(), z.copy(), z.copy()
        self.Fm = np.zeros((0, 3))
        self.slip = np.zeros(0)
        self.P_inner = self.L_inner = None
        self._Fm_prev = None
        if rig is not None:
            self.v_end, self.omega_end = rig[5], rig[6]
        return z.copy(), z.copy()

    @staticmethod
    def _bodies(rig):
        """The agglomerates' arrays as :class:`state.Bodies` (dummies for prescribed motion),
        with the 6x6 systems and their solutions."""
        if rig is not None:
            sph_agg, arm, mass, Iw, Iinv, va, wa, agg_first, order = rig
        else:
            sph_agg, arm, mass, Iw, Iinv, va, wa, agg_first, order = _EI, _E2, _E1, _E3, _E3, _E2, _E2, _EI, _EI
        NA = mass.size
        return Bodies(sph_agg, agg_first, order, arm, mass, Iw, Iinv, va, wa, np.zeros((NA, 6, 6)), np.zeros((NA, 6)))

    def _clusters(self, c, bodies, implicit):
        """The clusters of spheres that share no stencil node and no inner cell with the others
        (their spheres ``cl_sph[cl_first[k]:cl_first[k + 1]]``) and the cluster of each sphere."""
        nsph = c.shape[0]
        while True:
            cap = self._buf["pi"].shape[0] if "pi" in self._buf else 64 * nsph
            pi = self._work("pi", cap, (), np.int64)
            pj = self._work("pj", cap, (), np.int64)
            ps = self._work("ps", cap, (3,), np.int64)
            npair = pair_list(c, self._cut_cl, self._dims_f, self._per, self._all_images, pi, pj, ps)
            if npair >= 0:
                break
            self._work("pi", 2 * (-npair), (), np.int64)
        cl_of = self._work("cl_of", nsph, (), np.int64)
        cl_first = self._work("cl_first", nsph + 1, (), np.int64)
        cl_sph = self._work("cl_sph", nsph, (), np.int64)
        ncl = clusters((npair, pi, pj), nsph, bodies.sph_agg, bodies.mass.size, implicit, (cl_of, cl_first, cl_sph))
        self._body_key = None
        if implicit and nsph > 1:
            # a broken agglomerate's parts need not hold consecutive spheres: every pass then
            # walks the spheres of each cluster (and of the shared ones, ``_share_out``) body by
            # body, the spheres of a body ascending, so that a body's spheres form one unit of
            # the load updates and both paths sum in one order at any thread count
            key = bodies.order[bodies.first[bodies.sph_agg]]  # first sphere of each sphere's body
            if np.any(np.diff(key) < 0):
                self._body_key = key
                cl_sph[:nsph] = np.lexsort((np.arange(nsph), key, cl_of[:nsph]))
        return cl_first[:ncl + 1], cl_sph, cl_of

    #: with more than one worker, clusters of more than SPLIT_SHARE * nsph / nworkers spheres
    #: are forced by all workers together (owner-computes), the others each by one worker
    SPLIT_SHARE = 0.5

    def _share_out(self, cl_first, cl_sph, nwork):
        """The clusters left to one worker each (:class:`state.ClusterQueue`, largest first) and
        the spheres of the others (ascending), which all workers force together: with more than
        one worker, the clusters larger than ``SPLIT_SHARE * nsph / nwork``, which would keep one
        worker busy while the others wait (at a = 3 the spheres' reach joins most of a dense
        suspension into one cluster)."""
        sizes = np.diff(cl_first)
        share = sizes > self.SPLIT_SHARE * cl_sph.size / nwork if nwork > 1 else np.zeros(sizes.size, dtype=bool)
        order = np.flatnonzero(~share)
        order = np.ascontiguousarray(order[np.argsort(-sizes[order], kind="stable")], dtype=np.int64)
        big = (np.sort(np.concatenate([cl_sph[cl_first[k]:cl_first[k + 1]] for k in np.flatnonzero(share)]))
               if share.any() else np.zeros(0, dtype=np.int64))
        return (ClusterQueue(order, np.zeros(1, dtype=np.int64), cl_first, cl_sph),
                np.ascontiguousarray(big, dtype=np.int64))

    def _owners(self, c, fp, nwork, bodies, implicit, big):
        """Who does what in the phases of the forcing over the spheres ``big``
        (:class:`state.Owners`, ``forcing.plan_owners``): the z-slab of each worker, its spheres,
        the worker of every plane of every box; and the number of units of the load updates."""
        nsph = c.shape[0]
        geo = self.fluid.geometry
        ow = Owners(self._work("home_first", nwork + 1, (), np.int64), self._work("home_list", nsph, (), np.int64),
                    self._work("home_of", nsph, (), np.int64), self._work("zown", nsph, (self._B,), np.int64),
                    self._work("unit_first", nsph + 1, (), np.int64), big)
        nunit = plan_owners(c, fp.o, self._B, geo.nz, bool(geo.periodic[2]), nwork, implicit, bodies.sph_agg, big,
                            ow)
        return ow, nunit

    def _footprints(self, c, cl_of, ncl):
        """The footprints of the spheres at ``c``, their x-runs and the number of slots K."""
        nsph = c.shape[0]
        B = self._B
        NZ, NY, NX = self.fluid.shape
        geo = self.fluid.geometry
        nx, per_x = geo.nx, bool(geo.periodic[0])
        fp = Footprint(self._work("o", nsph, (3,), np.int64), self._work("row_id", nsph, (B, B), np.int64),
                       self._work("xa", nsph, (B, B), np.int64), self._work("xb", nsph, (B, B), np.int64),
                       self._work("Tbox", nsph, (B * B * B,), np.int32))
        footprints(c, self._ext, self.r_marker, self._hw, self._R_in, B, self._dims, self._per, NY,
                   fp.o, fp.row_id, fp.xa, fp.xb)
        nrows = NZ * NY
        cap = nsph * B * B
        work = tuple(self._work(name, n, (), np.int64) for name, n in
                     (("cnt", nrows + 1), ("ent_s", cap), ("ent_l", cap), ("ent_c", cap)))
        full = Runs(*(self._work(name, cap, (), np.int64) for name in
                      ("run_row", "run_x0", "run_len", "run_base", "run_cl")),
                    self._work("row_first", nrows + 1, (), np.int64))
        tmp = Runs(self._work("tmp_row", cap, (), np.int64), self._work("tmp_x0", cap, (), np.int64),
                   self._work("tmp_len", cap, (), np.int64), _EI, self._work("tmp_cl", cap, (), np.int64), _EI)
        nr, K = merge_runs(fp, nx, per_x, nrows, cl_of, ncl, work, tmp, full)
        runs = Runs(*(a[:nr] for a in full[:5]), full.row_first)
        fill_boxes(fp, nx, per_x, runs, K)
        return fp, runs, K

    def _nodes(self, runs, K):
        """Moments of the pre-collision populations on the runs and the node velocities."""
        fl = self.fluid
        geo = fl.geometry
        nodes = Nodes(self._work("G", K + 1, (4,)), self._work("U", K + 1, (4,)), self._work("A", K + 1),
                      np.ascontiguousarray(fl.body_force, dtype=np.float64))
        fl.moments_on_runs(runs.row, runs.x0, runs.length, runs.base, nodes.G)
        node_state(runs, fl.shape[2], geo.nx, bool(geo.periodic[0]), self._solid, nodes, K)
        return nodes

    def _marker_set(self, M):
        """The per-marker arrays of a step of M markers, and whether it starts warm (from the
        previous step's marker forces)."""
        S1 = self.S1
        self._fm_flip = not self._fm_flip  # two buffers: this step's and the last
        Fm = self._work("Fm_a" if self._fm_flip else "Fm_b", M, (3,))
        slip = self._work("slip_a" if self._fm_flip else "slip_b", M)
        warm = bool(self.warm_start and self._Fm_prev is not None and self._Fm_prev.shape == (M, 3))
        mk = MarkerSet(self.offsets, self._work("W", M, (3 * S1,)), self._work("T0", M, (), np.int64),
                       self._work("mnorm", M), self._work("rm", M), self._work("beta", M), self._work("e", M, (3,)),
                       slip, self._Fm_prev if warm else Fm, Fm, self._work("dFm", 2 * M, (3,)).reshape(2, M, 3))
        return mk, warm

    def _inner_fluid(self, nsph):
        """The inner-fluid momenta of this step (filled by the forcing) and the previous one's,
        and whether there is a previous one."""
        P0 = np.zeros((nsph, 3))
        L0 = np.zeros((nsph, 3))
        have_prev = bool(self.inner == "lattice" and self.P_inner is not None and self.P_inner.shape == (nsph, 3))
        Pp = self.P_inner if have_prev else P0
        Lp = self.L_inner if have_prev else L0
        return InnerFluid(P0, L0, np.zeros(nsph), Pp, Lp), have_prev

    def _finish(self, runs, nodes, mk, inn, bodies, loads, implicit, ncl):
        """The node force of the step on the slots, and the step's outputs."""
        fl = self.fluid
        geo = fl.geometry
        K = nodes.G.shape[0] - 1
        self._node_force = self._work("node_force", 3 * K, (), fl.dtype)
        node_force(runs, fl.shape[2], geo.nx, bool(geo.periodic[0]), self._solid, nodes, K, self._node_force)
        self._field_now = False
        self._runs = runs
        self._Fm_prev = mk.Fm if self.warm_start else None
        self.F_ibm, self.T_ibm = loads.Fibm, loads.Tibm
        self.F_inner = loads.F - loads.Fibm
        self.T_inner = loads.T - loads.Tibm
        if self.inner == "lattice":
            self.P_inner, self.L_inner = inn.P0 + loads.Fin, inn.L0 + loads.Tin
            self.inner_volume = inn.vol
        self.Fm, self.slip = mk.Fm, mk.slip
        if implicit:
            self.v_end, self.omega_end = bodies.va, bodies.wa
            self.L_end = np.einsum("aij,aj->ai", bodies.Iw, bodies.wa)
        self.n_clusters = ncl

    def clear(self):
        """End the step (call after the fluid step): ``force``, ``node_force`` and ``slot_runs``
        are None until the next call. Nothing is written: the node force lives on the slots."""
        self._runs = None
