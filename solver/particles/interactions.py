"""Short-range sphere interactions: the ``Interactions`` object that keeps the Verlet lists and runs
the radial lubrication (eqs A2/A3) and soft-sphere repulsion (eq. A4) kernels on them.

Modules: ``params`` (InteractionParams), ``surfaces`` (ContactGeometry, gaps to walls and ridge),
``verlet`` (pair and wall lists, from ``neighbours``), ``soft_sphere`` (eq. A4), ``lubrication``
(eq. A3, explicit and implicit), ``forces`` (the explicit force kernels over the lists). The names
used elsewhere are re-exported here.

Laws (lattice units, one sphere radius ``a`` for all spheres)
------------------------------------------------------------
Gap and direction of a pair: ``s = |r1 - r2| - 2a``, ``n = (r1 - r2)/|r1 - r2|`` (minimum image in
periodic directions), relative centre velocity ``u12 = u1 - u2``.

* Radial lubrication, Nguyen & Ladd (2002) form of the seed's eq. A3 (A2 minus its value at the
  cut-off, so the correction vanishes continuously at ``s0``)::

      F_1 = -C mu a^2 (u12 . n) (1/s_e - 1/s0) n   for s < s0 = 0.2 a,   F_2 = -F_1,

  ``s_e = max(s, delta)`` with the saturation gap ``delta = 2e-4 a``. ``C = 3 pi / 2`` (the classical
  leading term for two equal spheres, option ``"classical"``, default) or ``C = 3 pi`` (the
  prefactor printed in the seed's eq. A2, option ``"seed"``); physics sheet section 4d. Option
  ``"calibrated"``: ``zeta = 3 pi mu a (lambda_exact - lambda_IBM)`` for s < 0.5a instead, the exact
  two-sphere law minus the tabulated resolved resistance (``squeeze``, ``lubrication`` docstrings).
  Sphere-wall lubrication (optional, off by default): same form with ``C = 6 pi`` and ``u12`` the
  sphere velocity (walls at rest), ``n`` the outward wall normal.
  Pairs of spheres of one agglomerate never interact (rigid bodies).
* Soft-sphere repulsion, eq. A4 of the seed: a linear spring along ``n``,
  ``F_1 = k (delta0 - s) n`` for ``s < delta0``; ``delta0 = 0.015 a`` for sphere-sphere and
  ``0.0075 a`` for sphere-wall contacts, one stiffness ``k = 0.75 (u_tau^2/delta0_ss^2) m0`` with
  ``m0 = rho_s (4 pi/3) a^3``, i.e. the spring work from ``s = delta0`` to ``s = 0`` is 0.75 times
  the kinetic energy ``m0 u_tau^2/2``. Radial, frictionless, elastic. Elastic energy of a contact:
  ``k (delta0 - s)^2 / 2``.

All forces are radial (through the sphere centres), so they exert no torque about a sphere centre;
the torque on an agglomerate is ``(r_i - r_a) x F_i``, formed downstream (``rigid.assemble_loads``).

Geometry
--------
``ContactGeometry`` (``surfaces``): periodic axes or plane walls, and an optional contraction ridge.

Stiffness and time stepping (physics sheet sections 0.5 and 5)
-------------------------------------------------------------
In the seed's lattice units (a = 6, nu = 1.614, rho_s = 2.5, u_tau = 0.034965) ``k = 256``; a
sphere-sphere contact lasts ``pi sqrt(m0/(2k)) = 6.6`` steps, a sphere-wall one ``pi sqrt(m0/k) =
9.3`` steps, and explicit Euler lubrication at dt = 1 is unstable below gaps of ~0.11 lu (classical)
or ~0.2 lu (seed, and walls), far above the saturation gap 1.2e-3 lu, where the damping rate is
``C mu a^2 / delta / m_red ~ 200`` per step. What this module provides:

1. Cheap force kernels on a Verlet pair list, meant to be called at every particle sub-step
   (``InteractionParams.substeps`` gives the count for a target resolution of a contact). The
   soft-sphere spring is integrated explicitly by the caller (velocity Verlet, symplectic:
   elastic collisions stay elastic to O(dt^2)).
2. An implicit treatment of lubrication (``implicit_lubrication``): the force is linear in the
   relative normal velocity ``g = u12 . n``, ``F_1 = -zeta(s) g n`` with ``zeta = C mu a^2 Phi'(s)``.
   Per link (pair or sphere-wall) the impulse over a step is solved implicitly in g with ``W`` the
   inverse effective mass of the link along n, including the rotation of both agglomerates:
   ``W = 1/M_A + (d_1 x n).I_A^-1 (d_1 x n) + (same for B)``, ``d`` the lever arm of the sphere.

   * ``"frozen-gap"``: linearised backward Euler with the gap of the start of the step,
     ``J = -zeta(s) dt g_new``, i.e. ``g_new = g*/(1 + zeta dt W)``. Unconditionally stable, no sign
     reversal; the explicit rate is recovered when ``zeta dt W << 1``. But a sphere that moves by
     more than its gap in one step still sees the damping of the old, larger gap, and can run
     into contact (tested: a pair approaching at 20 u_tau, dt = 1, overlaps by 0.085 lu instead of
     stopping at 0.025 lu).
   * ``"gap-integral"`` (default): the same backward Euler with the damping averaged over the gap
     swept in the step, ``J = -C mu a^2 [Phi(s + g_new dt) - Phi(s)]`` (a discrete-gradient
     update; ``Phi`` is the primitive of 1/s_e - 1/s0, :func:`lubrication_potential`). The
     impulse of an approach then depends on the gaps only, as for the continuous law, so an
     isolated pair stops at the exact gap for any dt, and g keeps its sign. One scalar monotone
     equation per link, solved by safeguarded Newton. Call it just before the position update
     over the same dt.

   Links are processed one after the other on the updated velocities (Gauss-Seidel). Several
   links on one body are coupled; ``n_sweeps > 1`` iterates with accumulated impulses towards the
   coupled implicit solution (for ``"frozen-gap"``: ``(M + dt sum_l zeta_l n_l n_l^T) v = M v*``).
   The full effective mass (with rotation) is used rather than the translational reduced mass of
   the two agglomerates: with a too small ``W`` a stiff link would overshoot through the
   rotational compliance, which is what the implicit step is there to prevent.

Suggested use in the coupled step (hydrodynamic loads held fixed over one lattice step, split in
``n = params.substeps()`` particle sub-steps of ``h = 1/n``): per sub-step, kick the agglomerates by
``h/2`` with hydrodynamic + soft-sphere loads; apply ``implicit_lubrication(h, ...)``; drift by
``h``; refresh sphere positions and velocities; evaluate ``forces(..., explicit_lubrication=False)``;
kick by ``h/2``. With ``rigid.Agglomerates`` (which stores angular momentum), give the kernel copies
of ``v`` and ``omega`` and apply the returned sphere impulses instead, ``F = impulse`` through
``rigid.assemble_loads`` with ``v += F/m`` and ``L += T``: the same velocity change. The impulse
divided by h is the lubrication force on each sphere for the contact-force analysis (eq. 4).
Sphere-wall lubrication is off by default (the seed does not say it used it).

Neighbour search
----------------
``verlet.build_pair_list`` takes the pairs of different agglomerates within the list radius
``r_list = 2a + cutoff gap + skin`` from the one pair search (``neighbours.pair_list``, through
``neighbours.unique_pairs``: nearest image on periodic axes), listed in the order of a cell-list
sweep (``verlet._sweep_order``): the Gauss-Seidel sweep of the implicit lubrication visits the
links in list order, so the order is part of the result. ``build_wall_list`` keeps the spheres
within ``a + wall cutoff gap + skin`` of a surface. ``Interactions`` rebuilds both when a sphere
has moved more than half the skin since the last build (Verlet list), so that nothing in the
cut-off is missed. When the lists are empty a call costs only that displacement check: no force kernel runs.
"""
from dataclasses import dataclass

import numpy as np

from .forces import pair_forces, wall_forces
from .lubrication import (IMPLICIT_SCHEMES, LubLaw, RigidBodies, implicit_lubrication,  # noqa: F401
                          lubrication_increment, lubrication_potential)
from .params import PREFACTORS, WALL_PREFACTOR, InteractionParams  # noqa: F401
from .soft_sphere import ContactList, SpringLaw
from .surfaces import (GEOM_H, GEOM_LX, GEOM_LY, GEOM_LZ, GEOM_PX, GEOM_PY, GEOM_PZ,  # noqa: F401
                       GEOM_SIZE, GEOM_SYM, GEOM_W, GEOM_XC, N_SURF, SURF_RIDGE_HI, SURF_RIDGE_LO,
                       SURF_X0, SURF_X1, SURF_Y0, SURF_Y1, SURF_Z0, SURF_Z1, SURFACE_NAMES,
                       ContactGeometry, surface_gap, wall_gaps)
from .verlet import build_pair_list, build_wall_list, max_displacement2


@dataclass
class ContactStats:
    """Counters of one force evaluation: engaged springs, largest overlap max(0, -s)/a, links inside
    the lubrication cut-off, elastic energy of the springs; sphere-sphere (ss) and sphere-wall (sw)."""

    n_contacts_ss: int = 0
    max_overlap_ss: float = 0.0
    n_lub_ss: int = 0
    energy_ss: float = 0.0
    n_contacts_sw: int = 0
    max_overlap_sw: float = 0.0
    n_lub_sw: int = 0
    energy_sw: float = 0.0

    @property
    def n_contacts(self):
        return self.n_contacts_ss + self.n_contacts_sw

    @property
    def max_overlap(self):
        return max(self.max_overlap_ss, self.max_overlap_sw)

    @property
    def elastic_energy(self):
        return self.energy_ss + self.energy_sw



# ---------------------------------------------------------------------------------------------
# orchestration
# ---------------------------------------------------------------------------------------------
def _f64(x):
    return np.ascontiguousarray(x, dtype=np.float64)


def _check_indices(pairs, wall_list, n):
    """Stop with a clear message when a list names a sphere that does not exist (kernels do not
    check their indices: a stale or half-written numba cache once returned such lists)."""
    for name, idx in (("pair", pairs), ("wall", wall_list)):
        bad = idx[(idx < 0) | (idx >= n)]
        if bad.size:
            raise RuntimeError(f"the {name} list names sphere {int(bad[0])} of {n} spheres: the compiled kernels "
                               "are not this code's (a stale numba cache?); delete the .nbi/.nbc files under "
                               "solver/**/__pycache__ and run again")


class Interactions:
    """Neighbour lists and force evaluation for one set of spheres.

    ``params``: InteractionParams; ``geometry``: ContactGeometry. Arrays: ``pos``, ``vel`` (nsph, 3)
    float64 sphere centres and centre velocities; ``agg`` (nsph,) int64 agglomerate of each sphere.
    After each call the engaged springs are in ``contacts_ss`` (i, j, s) and ``contacts_sw``
    (i, surface id, s), each a tuple of arrays of the current length.
    Counters: ``n_builds`` (list rebuilds), ``n_kernel_calls`` (force/lubrication kernel launches).
    """

    def __init__(self, params, geometry):
        self.params = params
        self.geometry = geometry
        self.geom = geometry.as_array()
        p = params
        self.r_list = 2.0 * p.a + p.pair_gap_cutoff + p.skin
        self.wall_gap_list = p.wall_gap_cutoff + p.skin
        for d, L in enumerate((geometry.Lx, geometry.Ly, geometry.Lz)):
            if geometry.periodic[d] and not L > 2.0 * self.r_list:
                raise ValueError(f"periodic length {L} along axis {d} must exceed 2 r_list = {2 * self.r_list:g}")
        self.pairs = np.empty((0, 2), np.int64)
        self.wall_list = np.empty(0, np.int64)
        self._pos_ref = None
        self._agg_ref = None
        self.n_builds = 0
        self.n_kernel_calls = 0
        self._alloc_contacts(0, 0)

    def _alloc_contacts(self, npairs, nwall):
        self._ci = np.empty(max(npairs, 1), np.int64)
        self._cj = np.empty(max(npairs, 1), np.int64)
        self._cs = np.empty(max(npairs, 1))
        self._wi = np.empty(max(nwall * N_SURF, 1), np.int64)
        self._wq = np.empty(max(nwall * N_SURF, 1), np.int64)
        self._ws = np.empty(max(nwall * N_SURF, 1))
        self._nc_ss = 0
        self._nc_sw = 0

    @property
    def contacts_ss(self):
        n = self._nc_ss
        return self._ci[:n], self._cj[:n], self._cs[:n]

    @property
    def contacts_sw(self):
        n = self._nc_sw
        return self._wi[:n], self._wq[:n], self._ws[:n]

    def list_state(self):
        """The lists, their reference positions and the kernel counters, for :meth:`set_list_state`
        (a trial motion that must leave no trace: ``suspension.Suspension._predict``)."""
        return (self.pairs, self.wall_list, self._pos_ref, self._agg_ref, self.n_builds, self.n_kernel_calls,
                self._nc_ss, self._nc_sw, self._ci.copy(), self._cj.copy(), self._cs.copy(), self._wi.copy(),
                self._wq.copy(), self._ws.copy())

    def set_list_state(self, state):
        """Back to a :meth:`list_state`."""
        (self.pairs, self.wall_list, self._pos_ref, self._agg_ref, self.n_builds, self.n_kernel_calls,
         self._nc_ss, self._nc_sw, self._ci, self._cj, self._cs, self._wi, self._wq, self._ws) = state

    def build(self, pos, agg):
        """Rebuild the pair and wall lists now."""
        p = self.params
        pos = _f64(pos)
        agg = np.ascontiguousarray(agg, dtype=np.int64)
        if p.pair_enabled:
            self.pairs = build_pair_list(pos, agg, self.geom, self.r_list)
        else:
            self.pairs = np.empty((0, 2), np.int64)
        if p.wall_enabled:
            self.wall_list = build_wall_list(pos, p.a, self.geom, self.wall_gap_list)
        else:
            self.wall_list = np.empty(0, np.int64)
        _check_indices(self.pairs, self.wall_list, pos.shape[0])
        self._pos_ref = pos.copy()
        self._agg_ref = agg.copy()
        self.n_builds += 1
        self._alloc_contacts(self.pairs.shape[0], self.wall_list.shape[0])

    def update_neighbours(self, pos, agg):
        """Rebuild the lists if a sphere moved more than half the skin since the last build (or the
        spheres changed). Returns True when rebuilt."""
        ref = self._pos_ref
        if ref is None or ref.shape != pos.shape or not np.array_equal(self._agg_ref, agg):
            self.build(pos, agg)
            return True
        half = 0.5 * self.params.skin
        if max_displacement2(_f64(pos), ref, self.geom) > half * half:
            self.build(pos, agg)
            return True
        return False

    def checkpoint_lists(self):
        """The Verlet lists and their reference positions (arrays of a checkpoint; empty before
        the first build), for :meth:`restore_lists`."""
        if self._pos_ref is None:
            return {}
        return dict(pairs=self.pairs, wall=self.wall_list, pos_ref=self._pos_ref, agg_ref=self._agg_ref)

    def restore_lists(self, st):
        """The lists of :meth:`checkpoint_lists`, as they were (a resumed run rebuilds them when
        the uninterrupted one would have)."""
        if "pos_ref" not in st:
            return
        self.build(st["pos_ref"], st["agg_ref"])
        self.pairs = np.ascontiguousarray(st["pairs"], dtype=np.int64)
        self.wall_list = np.ascontiguousarray(st["wall"], dtype=np.int64)
        self._alloc_contacts(self.pairs.shape[0], self.wall_list.shape[0])

    def forces(self, pos, vel, agg, f_soft, f_lub, explicit_lubrication=True):
        """Soft-sphere forces into ``f_soft`` and, if ``explicit_lubrication``, lubrication forces
        into ``f_lub`` (both (nsph, 3), overwritten). Returns a ContactStats."""
        p = self.params
        pos = _f64(pos)
        self.update_neighbours(pos, agg)
        f_soft[:] = 0.0
        if f_lub is not None:
            f_lub[:] = 0.0
        self._nc_ss = self._nc_sw = 0
        st = ContactStats()
        lub_ss = bool(explicit_lubrication and p.lubrication)
        lub_sw = bool(explicit_lubrication and p.lubrication_wall)
        if (lub_ss or lub_sw) and f_lub is None:
            raise ValueError("f_lub is needed for explicit lubrication")
        flub = f_lub if (lub_ss or lub_sw) else f_soft
        velf = _f64(vel) if (lub_ss or lub_sw) else pos
        kernel_args = (self.geom, p.a)
        if self.pairs.shape[0] and (p.soft_sphere or lub_ss):
            self.n_kernel_calls += 1
            law = SpringLaw(bool(p.soft_sphere), p.k, p.delta0_ss)
            res = pair_forces(pos, velf, self.pairs, *kernel_args, law, p.pair_lub_law(lub_ss), f_soft, flub,
                              ContactList(self._ci, self._cj, self._cs))
            self._nc_ss = res[0]
            st.n_contacts_ss, st.max_overlap_ss, st.n_lub_ss, st.energy_ss = res
        if self.wall_list.shape[0] and (p.soft_sphere_wall or lub_sw):
            self.n_kernel_calls += 1
            res = wall_forces(pos, velf, self.wall_list, *kernel_args,
                              SpringLaw(bool(p.soft_sphere_wall), p.k, p.delta0_sw),
                              p.wall_lub_law(lub_sw), f_soft, flub,
                              ContactList(self._wi, self._wq, self._ws))
            self._nc_sw = res[0]
            st.n_contacts_sw, st.max_overlap_sw, st.n_lub_sw, st.energy_sw = res
        return st

    def implicit_lubrication(self, dt, pos, agg, arm, bodies, impulse, n_sweeps=1, scheme="gap-integral"):
        """Implicit lubrication over dt (see :func:`implicit_lubrication`): updates the velocities
        ``bodies.v``, ``bodies.w`` (nagg, 3) of the ``RigidBodies`` ``bodies`` in place and adds the
        sphere impulses into ``impulse`` (nsph, 3). ``arm`` (nsph, 3) lever arms r_i - r_a;
        ``bodies.inv_mass`` (nagg,), ``bodies.inv_inertia`` (nagg, 3, 3). ``scheme``:
        ``"gap-integral"`` (default) or ``"frozen-gap"``. Returns the number of links."""
        p = self.params
        if scheme not in IMPLICIT_SCHEMES:
            raise ValueError(f"scheme = {scheme!r} is outside the allowed set {tuple(IMPLICIT_SCHEMES)}")
        if not (p.lubrication or p.lubrication_wall):
            return 0
        pos = _f64(pos)
        self.update_neighbours(pos, agg)
        if not (self.pairs.shape[0] and p.lubrication) and not (self.wall_list.shape[0] and p.lubrication_wall):
            return 0
        self.n_kernel_calls += 1
        return implicit_lubrication(
            float(dt), (pos, np.ascontiguousarray(agg, dtype=np.int64), _f64(arm)), (self.pairs, self.wall_list),
            self.geom, p.a, p.pair_lub_law(p.lubrication),
            p.wall_lub_law(p.lubrication_wall),
            RigidBodies(bodies[0], bodies[1], _f64(bodies[2]), _f64(bodies[3])), int(n_sweeps),
            IMPLICIT_SCHEMES[scheme], impulse)

    def wall_gaps(self, pos):
        """Gap of every sphere to every surface (nsph, N_SURF), +inf where a surface is absent."""
        pos = _f64(pos)
        out = np.empty((pos.shape[0], N_SURF))
        wall_gaps(pos, self.params.a, self.geom, out)
        return out
