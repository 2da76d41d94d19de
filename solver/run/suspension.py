"""Agglomerates carried by the fluid: one coupled lattice time step and the per-contact loads.

Per lattice step (dt = 1):

1. ``fluid.prepare()``; the immersed boundaries (``solver/ibm/ibm.py``) compute the hydrodynamic load
   of every sphere, implicitly coupled to the rigid-body motion over the step, with the
   interaction loads of the step as the other loads: where a soft-sphere spring (eq. A4) acts or
   can engage within the step, the net contact load of a trial step (springs and implicit
   lubrication together, with the previous step's hydrodynamic load; :meth:`Suspension._predict`),
   otherwise none; ``fluid.step(ibm.node_force, ibm.slot_runs)``.
2. The agglomerates move (eq. 2 of the seed, ``solver/particles/rigid.py``) with the hydrodynamic load held
   over the step. When no spring can engage within the step, that is one step; otherwise the step
   is split into sub-steps (velocity Verlet for the soft-sphere springs of eq. A4, implicit
   lubrication of eq. A3 before each drift, its Gauss-Seidel sweeps converged; ``solver/particles/interactions.py``).
   The number of sub-steps resolves a sphere-sphere contact by ``steps_per_contact`` sub-steps.
3. The interaction forces of the step (the spring force at its end, the lubrication impulse over
   it, which is the mean lubrication force) are kept for eqs 3-4. Lubrication without a spring
   is an implicit velocity correction after the hydrodynamic update, which the immersed
   boundaries do not see.

Why the trial step (a contact the coupling treats implicitly). The markers are driven to the
velocity each body will have at the end of the step, given its other loads. With the spring
force of the start of the step as that load (the scheme before), a pair pressed together is
forced apart in the fluid by the whole spring, while the implicit lubrication of the sub-steps
cancels most of it: the fluid is driven to a separation the bodies do not make, and the
hydrodynamic load that comes back presses them into overlap (Mach 0.07 to 0.44 within 3 steps on
the four spheres of a broken tetrahedron; docs/notes/2026-12-24-contacts.md). The trial step
hands the coupling the contact load the bodies will feel, including the lubrication. What is
still lagged is the hydrodynamic load inside the trial; on a contact held by its spring the
contact takes up any change of it, so the error of one step is the change of the hydrodynamic
load, which the next coupling reduces by the fluid's share ``m_f / (m + m_f) < 1`` of the added
mass: a contracting iteration, whatever the stiffness. Steps without a spring in reach are
computed as before, bitwise.

Model only what the scene needs: with interactions switched off, or with nothing within their
range, no sub-step is taken and no force kernel runs.
"""
import math

import numpy as np

from ..particles import contacts
from ..particles.lubrication import RigidBodies
from ..particles import rigid
from ..particles.neighbours import minimum_image


#: most Gauss-Seidel sweeps of the implicit lubrication per (sub-)step: enough to converge the
#: links of spheres pressed together in a cluster (the four single spheres of a broken
#: tetrahedron: 30 sweeps), which one sweep leaves far from the coupled solution, so that they
#: creep into overlap; isolated links stop after their first sweep (``lubrication._gauss_seidel``)
LUB_SWEEPS = 50


class LostParticle(RuntimeError):
    """An agglomerate left the fluid domain or its state is not finite."""


class Suspension:
    """Rigid agglomerates (``rigid.Agglomerates``) coupled to a ``Fluid`` by an ``ibm.IBM``,
    with short-range ``interactions.Interactions`` (or None for none)."""

    def __init__(self, fluid, bodies, ibm_obj, inter=None, steps_per_contact=20, fixed=False):
        self.fluid = fluid
        self.bodies = bodies
        self.ibm = ibm_obj
        self.inter = inter
        self.fixed = bool(fixed)
        nsph = bodies.r.shape[0]
        self.f_soft = np.zeros((nsph, 3))
        self.f_lub = np.zeros((nsph, 3))
        self.Fh = np.zeros((nsph, 3))
        self.Th = np.zeros((nsph, 3))
        self._zeros = np.zeros((nsph, 3))
        self.n_sub = 1
        if inter is not None:
            self.n_sub_contact = max(1, int(math.ceil(steps_per_contact / inter.params.contact_half_period_ss)))
        #: external loads per agglomerate (N, 3): force and torque held constant (e.g. a drive), or None
        self.F_ext = None
        self.T_ext = None
        self.collisions = 0  # contact events started so far
        self._engaged = set()
        self.max_overlap = 0.0  # largest overlap / a since the last sample
        self.sub_steps_taken = 0

    # -- one lattice step -----------------------------------------------------------------------
    def step(self):
        fl, b = self.fluid, self.bodies
        fl.prepare()
        if self.fixed:
            Fh, Th = self.ibm.forces(b.r, np.zeros_like(b.r), np.zeros_like(b.r))
        else:
            n = self._substeps_needed()  # the bodies do not move before _move: one decision per step
            F_o, T_o = self._contact_loads(n)
            if self.F_ext is not None:
                F_o = self.F_ext if F_o is None else F_o + self.F_ext
                T_o = self.T_ext if T_o is None else T_o + self.T_ext
            Fh, Th = self.ibm.forces_for(b, F_o, T_o)
        self.Fh, self.Th = Fh, Th
        fl.step(self.ibm.node_force, self.ibm.slot_runs)  # the node force, read along its runs
        self.ibm.clear()
        if self.fixed:
            return
        self._move(n)
        self._check()

    def _move(self, n):
        """The agglomerates over one lattice step with the hydrodynamic load ``Fh``, ``Th`` held:
        one step, or ``n`` sub-steps when a spring may engage (:meth:`_substeps_needed`; module
        docstring, point 2)."""
        b = self.bodies
        if n == 1 and not self.f_soft.any():
            F, T = b.loads(self.Fh, self.Th)
            if self.F_ext is not None:
                F, T = F + self.F_ext, T + self.T_ext
            b.advance(F, T, 1.0)
            self.f_lub[:] = 0.0
            self._lubricate_only()
        else:
            self._substep(n)

    def _contact_loads(self, n):
        """The interaction loads (N, 3) on the agglomerates that the immersed boundaries take as
        the other loads of this step (``n``: its sub-steps), or (None, None) when no spring acts or
        can engage within the step (then lubrication alone, an implicit correction after it, as
        before).

        Where a spring acts, the loads are those of a trial step (:meth:`_predict`): the motion of
        the step with the hydrodynamic load of the previous step, springs and implicit
        lubrication together, its net momentum change less the hydrodynamic and external
        impulses. Taking the spring force of the start of the step instead lets the markers be
        driven to a motion the contact does not make: on a pair pressed together the implicit
        lubrication cancels most of the spring, and the fluid is forced to the separation the
        spring alone would give (docs/notes/2026-12-24-contacts.md)."""
        if self.inter is None or not (self.f_soft.any() or n > 1):
            return None, None
        return self._predict(n)

    def _predict(self, n):
        """Net contact loads (force, torque about the centre of mass; (N, 3)) of a trial step of
        ``n`` sub-steps with the previous step's hydrodynamic load; every state the trial touches
        is restored."""
        b, inter = self.bodies, self.inter
        saved = (b.x.copy(), b.v.copy(), b.q.copy(), b.L.copy(), self.f_soft.copy(), self.f_lub.copy(),
                 self.max_overlap, self.collisions, self._engaged, self.sub_steps_taken, inter.list_state())
        FhA, ThA = b.loads(self.Fh, self.Th)
        self._move(n)
        F = b.m[:, None] * (b.v - saved[1]) - FhA
        T = b.L - saved[3] - ThA
        if self.F_ext is not None:
            F, T = F - self.F_ext, T - self.T_ext
        for arr, old in zip((b.x, b.v, b.q, b.L, self.f_soft, self.f_lub), saved):
            arr[:] = old
        b.update_spheres()
        self.max_overlap, self.collisions, self._engaged, self.sub_steps_taken = saved[6:10]
        inter.set_list_state(saved[10])
        return F, T

    def _substeps_needed(self):
        """1 when no spring can engage within this step, else the contact-resolving count."""
        inter = self.inter
        if inter is None:
            return 1
        b = self.bodies
        p = inter.params
        inter.update_neighbours(b.r, b.agg)
        if inter.pairs.shape[0] == 0 and inter.wall_list.shape[0] == 0:
            return 1
        vmax = float(np.sqrt((b.vs ** 2).sum(axis=1).max())) if b.vs.size else 0.0
        reach = 2.0 * vmax + 1e-12
        if inter.pairs.shape[0] and p.soft_sphere:
            i, j = inter.pairs[:, 0], inter.pairs[:, 1]
            d = b.r[i] - b.r[j]
            g = inter.geometry
            for ax, L in enumerate((g.Lx, g.Ly, g.Lz)):
                d[:, ax] = minimum_image(d[:, ax], L, g.periodic[ax])
            gap = np.sqrt((d * d).sum(axis=1)) - 2.0 * p.a
            if gap.min() - reach < p.delta0_ss:
                return self.n_sub_contact
        if inter.wall_list.shape[0] and p.soft_sphere_wall:
            gap = inter.wall_gaps(b.r[inter.wall_list]).min()
            if gap - 0.5 * reach < p.delta0_sw:
                return self.n_sub_contact
        return 1

    def _lubricate_only(self):
        """Single step without springs: implicit lubrication over dt = 1 (if any link is close)."""
        inter = self.inter
        if inter is None or not (inter.params.lubrication or inter.params.lubrication_wall):
            return
        b = self.bodies
        J = np.zeros_like(self.f_lub)
        v, w = b.v.copy(), b.omega.copy()
        n_links = inter.implicit_lubrication(1.0, b.r, b.agg, b.arm, RigidBodies(v, w, 1.0 / b.m, np.linalg.inv(b.inertia_world())),
                                             J, n_sweeps=LUB_SWEEPS)
        if n_links:
            FJ, TJ = b.loads(J, self._zeros)
            b.v += FJ / b.m[:, None]
            b.L += TJ
            b.update_spheres()
            self.f_lub[:] = J

    def _substep(self, n):
        """Velocity Verlet over n sub-steps with implicit lubrication (see module docstring)."""
        b, inter = self.bodies, self.inter
        h = 1.0 / n
        FhA, ThA = b.loads(self.Fh, self.Th)
        if self.F_ext is not None:
            FhA, ThA = FhA + self.F_ext, ThA + self.T_ext
        FsA, TsA = b.loads(self.f_soft, self._zeros)
        J = np.zeros_like(self.f_lub)
        lub = inter.params.lubrication or inter.params.lubrication_wall
        for _ in range(n):
            rigid.kick(b.v, b.L, b.m, FhA + FsA, ThA + TsA, 0.5 * h)
            b.update_spheres()
            if lub:
                imp = np.zeros_like(J)
                v, w = b.v.copy(), b.omega.copy()
                if inter.implicit_lubrication(h, b.r, b.agg, b.arm, RigidBodies(v, w, 1.0 / b.m, np.linalg.inv(b.inertia_world())),
                                              imp, n_sweeps=LUB_SWEEPS):
                    FJ, TJ = b.loads(imp, self._zeros)
                    b.v += FJ / b.m[:, None]
                    b.L += TJ
                    J += imp
            rigid.drift(b.x, b.v, b.q, b.L, b.Ib, h, b.Lx)
            b.update_spheres()
            st = inter.forces(b.r, b.vs, b.agg, self.f_soft, None, explicit_lubrication=False)
            self._record(st)
            FsA, TsA = b.loads(self.f_soft, self._zeros)
            rigid.kick(b.v, b.L, b.m, FhA + FsA, ThA + TsA, 0.5 * h)
        b.update_spheres()
        self.f_lub[:] = J  # impulse over dt = 1: the mean lubrication force of the step
        self.sub_steps_taken += n

    def _record(self, st):
        self.max_overlap = max(self.max_overlap, st.max_overlap)
        inter = self.inter
        now = set()
        i, j, _ = inter.contacts_ss
        now.update(zip(i.tolist(), j.tolist()))
        i, q, _ = inter.contacts_sw
        now.update((a, -1 - s) for a, s in zip(i.tolist(), q.tolist()))
        self.collisions += len(now - self._engaged)
        self._engaged = now

    @property
    def active_contacts(self):
        return len(self._engaged)

    def _check(self):
        b = self.bodies
        if not np.all(np.isfinite(b.x)) or not np.all(np.isfinite(b.v)):
            k = int(np.flatnonzero(~np.isfinite(b.x).all(axis=1) | ~np.isfinite(b.v).all(axis=1))[0])
            raise LostParticle(f"agglomerate {k} has a non-finite state")
        if self.inter is not None:
            gaps = self.inter.wall_gaps(b.r)
            worst = gaps.min(axis=1)
            k = int(np.argmin(worst))
            if worst[k] < -0.5 * b.a:
                raise LostParticle(f"sphere {k} of agglomerate {int(b.agg[k])} at {np.round(b.r[k], 2).tolist()} "
                                   f"is {-worst[k] / b.a:.2f} a inside a wall")

    # -- per-sphere and per-contact loads --------------------------------------------------------
    def sphere_loads(self):
        """All loads on the spheres of the last step: (F_i, T_i) (nsph, 3)."""
        return self.Fh + self.f_soft + self.f_lub, self.Th

    def contact_loads(self):
        """Eqs 3-4 and the split per contact point: ``(Fc, Tc, per_kind)`` (``solver.particles.contacts``)."""
        Fi, Ti = self.sphere_loads()
        return contacts.agglomerate_contacts(self.bodies, Fi, Ti)

    # -- checkpoints ------------------------------------------------------------------------------
    def get_state(self):
        b = self.bodies
        st = dict(x=b.x, v=b.v, q=b.q, L=b.L, f_soft=self.f_soft, f_lub=self.f_lub, Fh=self.Fh, Th=self.Th,
                  collisions=np.array(self.collisions), max_overlap=np.array(self.max_overlap),
                  sub_steps_taken=np.array(self.sub_steps_taken),
                  engaged=np.array(sorted(self._engaged), dtype=np.int64).reshape(-1, 2))
        if np.any(b.kind_id < 0):  # an agglomerate has broken or lost a bond: the bodies changed
            st.update(b.structure())
        for k, v in self.ibm.get_state().items():
            if v is not None:
                st[f"ibm_{k}"] = v
        if self.inter is not None:
            st.update({f"inter_{k}": v for k, v in self.inter.checkpoint_lists().items()})
        return {k: np.array(v) for k, v in st.items()}

    def set_state(self, st):
        b = self.bodies
        if "structure_m" in st:
            b.restore_structure(st)
        for k in ("x", "v", "q", "L"):
            getattr(b, k)[:] = st[k]
        b.update_spheres()
        self.f_soft[:], self.f_lub[:], self.Fh[:], self.Th[:] = st["f_soft"], st["f_lub"], st["Fh"], st["Th"]
        self.collisions = int(st["collisions"])
        self.sub_steps_taken = int(st["sub_steps_taken"])
        self.max_overlap = float(st["max_overlap"])
        self._engaged = {tuple(int(v) for v in row) for row in st["engaged"]}
        self.ibm.set_state({k[4:]: st[k] for k in st if k.startswith("ibm_")})
        if self.inter is not None:
            self.inter.restore_lists({k[6:]: v for k, v in st.items() if k.startswith("inter_")})


def contact_table(bodies):
    """Global numbering of the contact points: agglomerate of each contact (nc,), and its two
    spheres (nc, 2) in global sphere numbering, in agglomerate order."""
    agg, sph = [], []
    for a, kind in enumerate(bodies.kinds):
        _, pairs = rigid.shape(kind, bodies.a)
        for i, j in pairs:
            agg.append(a)
            sph.append((bodies.first[a] + i, bodies.first[a] + j))
    return np.array(agg, dtype=np.int64), np.array(sph, dtype=np.int64).reshape(-1, 2)


def gather_contacts(per_kind, contact_agg, n_agglomerates):
    """Per-contact normal force (nc,), force and torque vectors (nc, 3) in the order of
    :func:`contact_table` (``contact_agg``: its agglomerate column) from the per-kind results
    of ``contacts.agglomerate_contacts``; the intact agglomerates of a kind are bodies
    ``0..n_agglomerates - 1`` (the parts of broken ones are split by ``Bonds.split_fragments``)."""
    n_contacts = contact_agg.size
    Fn = np.zeros(n_contacts)
    Fv = np.zeros((n_contacts, 3))
    Tv = np.zeros((n_contacts, 3))
    start = np.zeros(n_agglomerates + 1, dtype=np.int64)
    start[1:] = np.cumsum(np.bincount(contact_agg, minlength=n_agglomerates))
    for kind, (sel, cl) in per_kind.items():
        nc = cl.normal.shape[1]
        idx = start[sel][:, None] + np.arange(nc)[None, :]
        Fn[idx] = cl.normal
        Fv[idx] = cl.force
        Tv[idx] = cl.torque
    return Fn, Fv, Tv
