"""Bonds of finite strength: which contact points of the agglomerates still hold, when and how
each failed, and into which rigid bodies an agglomerate falls apart.

Every contact point of an agglomerate (a row of ``suspension.contact_table``) is a bond. Its load
is the per-contact load of the Appendix of the seed at that step (eqs 3-4, split per contact
point; for a body that has lost a bond, the split of its own bond graph,
:meth:`Bonds.split_fragments` with ``contacts.GraphSplitter``), in the units of F_n*
(``mu gamma_w a^2``; couples in ``mu gamma_w a^3``):

* tensile: ``F_n > tensile`` (F_n tensile positive),
* compressive: ``-F_n > compressive``,
* tangential: ``|f - F_n n| > tangential``,
* moment: ``|t| > moment`` (bending and twisting couple at the contact point together).

A bond fails in the step whose load exceeds one of its limits (the mode is the limit exceeded
most, by load over strength); failure is irreversible. The loads of one step decide the
failures of that step only: a cascade (a load shifted onto the remaining bonds) shows in the
next step's split. After failures, the spheres of each affected body are regrouped by the bonds
still intact between them (connected components); a body that falls apart becomes one rigid
body per component (``rigid.Agglomerates.split``), one that stays connected keeps moving as
one rigid body with its new bond graph. An infinite strength is no limit; with every strength
infinite nothing here runs (the case has no ``Bonds``).

The time loop calls :meth:`Bonds.step` once per step of the statistics window; the bond
variables of the output file are declared here too (:meth:`Bonds.declare`, :meth:`Bonds.record`,
:meth:`Bonds.variables`).
"""
from typing import NamedTuple

import numpy as np

from .contacts import graph_splitter
from .neighbours import components
from .rigid import NSPHERES

#: failure modes; ``mode`` codes are 1 + their index (0: intact)
MODES = ("tensile", "compressive", "tangential", "moment")


def bond_loads(Fn, Fv, Tv, nhat):
    """Per bond (nc,): the load of each mode, ``(F_n, -F_n, |f - F_n n|, |t|)`` -> (4, nc)."""
    Ft = np.linalg.norm(Fv - Fn[:, None] * nhat, axis=1)
    return np.stack([Fn, -Fn, Ft, np.linalg.norm(Tv, axis=1)])


class Failures(NamedTuple):
    """The bonds that failed in one step: bond rows (k,), their sphere pairs (k, 2), modes (k,)
    (1 + index in :data:`MODES`), and the number of rigid bodies added by the regrouping."""

    rows: np.ndarray
    pairs: np.ndarray
    modes: np.ndarray
    new_bodies: int

    def describe(self):
        """The failure modes, comma separated (for the log)."""
        return ", ".join(MODES[m - 1] for m in self.modes)


class Bonds:
    """The bonds of all agglomerates: ``pairs`` (nc, 2) global sphere indices (force of the
    second on the first, normal from first to second), ``parent`` (nc,) their agglomerate,
    ``strengths`` (4,) of :data:`MODES` in F_n* units (``inf``: no limit); state ``intact``
    (nc,) and, per failed bond, its step, mode (1-4), loads (F_n*, tangential F*, couple*) and
    contact point (lattice units)."""

    def __init__(self, pairs, parent, strengths):
        self.pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self.parent = np.asarray(parent, dtype=np.int64)
        self.strengths = np.asarray(strengths, dtype=np.float64).reshape(4)
        nc = self.pairs.shape[0]
        self.intact = np.ones(nc, dtype=bool)
        self.fail_step = np.full(nc, -1, dtype=np.int64)
        self.fail_mode = np.zeros(nc, dtype=np.int8)
        self.fail_load = np.full((nc, 3), np.nan)
        self.fail_position = np.full((nc, 3), np.nan)
        n_parent = int(self.parent.max()) + 1 if nc else 0
        order = np.argsort(self.parent, kind="stable")
        cut = np.searchsorted(self.parent[order], np.arange(n_parent + 1))
        self._of_parent = [order[cut[p]:cut[p + 1]] for p in range(n_parent)]  # bond rows per agglomerate
        self._graphs = None

    @property
    def n(self):
        return self.pairs.shape[0]

    def check(self, Fn, Fv, Tv, nhat):
        """Bonds that fail under this step's loads (star units; NaN rows are broken bonds):
        ``(indices, modes (1-4), loads (k, 3) = F_n*, tangential F*, couple*)``."""
        L = bond_loads(Fn, Fv, Tv, nhat)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = L / self.strengths[:, None]
        ratio[:, ~self.intact] = 0.0
        ratio = np.where(np.isfinite(ratio), ratio, 0.0)
        worst = ratio.max(axis=0)
        idx = np.flatnonzero(worst > 1.0)
        modes = (np.argmax(ratio[:, idx], axis=0) + 1).astype(np.int8)
        return idx, modes, np.stack([L[0, idx], L[2, idx], L[3, idx]], axis=1)

    def fail(self, idx, modes, loads, step, positions):
        """Record the failures ``idx`` of step ``step`` (positions (k, 3): contact points)."""
        self.intact[idx] = False
        self.fail_step[idx] = step
        self.fail_mode[idx] = modes
        self.fail_load[idx] = loads
        self.fail_position[idx] = positions
        self._graphs = None

    def graph_of(self, spheres):
        """The intact bonds among ``spheres`` (global indices of one body, ascending) as local
        pairs (k, 2) and their bond indices (k,)."""
        spheres = np.asarray(spheres, dtype=np.int64)
        cand = np.concatenate([self._of_parent[p] for p in np.unique(self.parent_of_sphere[spheres])])
        pr = self.pairs[cand]
        inside = np.isin(pr, spheres).all(axis=1) & self.intact[cand]
        rows = np.ascontiguousarray(cand[inside])
        return np.searchsorted(spheres, self.pairs[rows]).reshape(-1, 2).astype(np.int64), rows

    @property
    def parent_of_sphere(self):
        """Agglomerate of each sphere that has a bond (-1 for spheres without one)."""
        if not hasattr(self, "_pos"):
            n = int(self.pairs.max()) + 1 if self.n else 0
            self._pos = np.full(n, -1, dtype=np.int64)
            self._pos[self.pairs[:, 0]] = self.parent
            self._pos[self.pairs[:, 1]] = self.parent
        return self._pos

    def fragment_graphs(self, bodies):
        """The bodies of kind FRAGMENT with an intact bond, grouped by their splitter
        (``contacts.graph_splitter`` of each body's own bond graph): ``[(splitter, bodies (k,),
        spheres (k, n), [bond rows of each])]``, built once per failure (a body's offsets in its
        own frame do not change between failures)."""
        if self._graphs is None:
            groups = {}
            for b in np.flatnonzero(bodies.kind_id < 0):
                spheres = bodies.spheres_of_body(b).copy()
                edges, rows = self.graph_of(spheres)
                if rows.size:
                    sp = graph_splitter(bodies.body[spheres] / bodies.a, edges, bodies.a)
                    groups.setdefault(id(sp), (sp, []))[1].append((int(b), spheres, rows))
            self._graphs = [(sp, np.array([m[0] for m in members]), np.stack([m[1] for m in members]),
                             [m[2] for m in members]) for sp, members in groups.values()]
        return self._graphs

    def regroup(self, bodies, failed):
        """Apply the failures of bonds ``failed`` to the rigid bodies (``rigid.Agglomerates``):
        each body that held one of them is split into its connected parts, or keeps its
        spheres with a new bond graph. Returns the number of new bodies."""
        touched = sorted({int(bodies.agg[self.pairs[c, 0]]) for c in failed})
        n0 = bodies.n
        for b in touched:
            spheres = bodies.spheres_of_body(b).copy()
            edges, _ = self.graph_of(spheres)
            parts = components(spheres.size, edges)
            if len(parts) > 1:
                bodies.split(b, [spheres[p] for p in parts])
            else:
                bodies.mark_fragment(b)
        self._graphs = None
        return bodies.n - n0

    def step(self, bodies, loads, step, period_x=0.0):
        """One step of the bond model: the bonds whose ``loads`` = (F_n*, F*, T*) of this step
        ((nc,), (nc, 3), (nc, 3); NaN rows: broken bonds) exceed a strength fail (recorded with
        ``step`` and their contact points, wrapped into [0, ``period_x``) where that is > 0),
        and the bodies of ``bodies`` (``rigid.Agglomerates``) are regrouped. Returns the
        :class:`Failures` (empty when none failed)."""
        Fn, Fv, Tv = loads
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        d = bodies.arm[j] - bodies.arm[i]  # both spheres of an intact bond are in one body
        nhat = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        idx, modes, failed_loads = self.check(Fn, Fv, Tv, nhat)
        if idx.size == 0:
            return Failures(idx, self.pairs[idx], modes, 0)
        pos = bodies.r[i[idx]] + bodies.a * nhat[idx]
        if period_x > 0:
            pos[:, 0] %= period_x
        self.fail(idx, modes, failed_loads, step, pos)
        return Failures(idx, self.pairs[idx], modes, self.regroup(bodies, idx))

    def split_fragments(self, bodies, Fc, Tc, Fn, Fv, Tv):
        """The Appendix split over each body's own bond graph for the bodies of kind ``FRAGMENT``
        (parts of a broken agglomerate, or agglomerates that have lost a bond;
        ``contacts.GraphSplitter``), written into the rows of their intact bonds of ``Fn`` (nc,),
        ``Fv``, ``Tv`` (nc, 3); the rows of broken bonds are set to NaN. ``Fc``, ``Tc`` (nsph, 3):
        eq. 4 per sphere (``contacts.agglomerate_contacts``). Returns the largest residual
        (force units)."""
        broken = ~self.intact
        Fn[broken] = np.nan
        Fv[broken] = np.nan
        Tv[broken] = np.nan
        resid = 0.0
        for sp, bs, sph, rows_of in self.fragment_graphs(bodies):
            cl = sp.split(bodies.q[bs], Fc[sph], Tc[sph])
            for k, rows in enumerate(rows_of):
                Fn[rows] = cl.normal[k]
                Fv[rows] = cl.force[k]
                Tv[rows] = cl.torque[k]
            resid = max(resid, float(cl.residual.max()))
        return resid

    # -- output (solver/io/netcdf.py) ------------------------------------------------------------
    def declare(self, lay):
        """The bond dimensions and per-sample variables of the output file (a ``netcdf.Layout``)."""
        t = ("time",)
        lay.coord("fragment_size", np.arange(1, max(NSPHERES.values()) + 1), "1", "number of primary spheres of a body")
        lay.coord("failure_mode", np.array(MODES), "1", "limit a bond can fail by")
        lay.record("bond_intact", t + ("contact",), "1", "bond (contact point) intact: 1, failed: 0", np.int8)
        lay.record("body_of_sphere", t + ("sphere",), "1",
                   "rigid body of each primary sphere (the agglomerate, or a fragment of it after a failure)", np.int64)
        lay.record("fragment_count", t + ("fragment_size",), "1", "number of rigid bodies of each size", np.int64)

    def record(self, bodies):
        """The per-sample bond variables of :meth:`declare` at the current state."""
        return dict(bond_intact=self.intact.astype(np.int8), body_of_sphere=bodies.agg.copy(),
                    fragment_count=self.fragment_sizes(bodies))

    def variables(self, steps_per_shear_time):
        """(name, dims, values, units, long_name) of the failures so far (rewritten at each flush)."""
        failed = self.fail_step >= 0
        t_fail = np.where(failed, self.fail_step / steps_per_shear_time, np.nan)
        return [
            ("bond_failure_t_star", ("contact",), t_fail, "1", "time t gamma_w of the step in which the bond failed (NaN: intact)"),
            ("bond_failure_mode", ("contact",), self.fail_mode, "1",
             f"limit the bond failed by: 0 intact, 1-{len(MODES)} = {' '.join(MODES)}"),
            ("bond_failure_Fn_star", ("contact",), self.fail_load[:, 0], "1",
             "normal force F_n* of the bond when it failed, tensile positive (NaN: intact)"),
            ("bond_failure_Ft_star", ("contact",), self.fail_load[:, 1], "1",
             "tangential force / (mu gamma_w a^2) of the bond when it failed (NaN: intact)"),
            ("bond_failure_moment_star", ("contact",), self.fail_load[:, 2], "1",
             "couple at the contact / (mu gamma_w a^3) when the bond failed (NaN: intact)"),
            ("bond_failure_position", ("contact", "vec"), self.fail_position, "1",
             "contact point of the bond when it failed, x in [0, nx) (lattice units; NaN: intact)"),
            ("bond_strength", ("failure_mode",), np.array(self.strengths), "1",
             "bond strengths of the failure modes (F_n* units; the moment / (mu gamma_w a^3); inf: no limit)"),
        ]

    def fragment_sizes(self, bodies, max_size=4):
        """Number of bodies of each size 1..max_size (max_size,)."""
        sizes = np.diff(bodies.first)
        return np.bincount(sizes, minlength=max_size + 1)[1:max_size + 1].astype(np.int64)

    _STATE = ("intact", "fail_step", "fail_mode", "fail_load", "fail_position")

    def get_state(self):
        return {f"bonds_{k}": np.array(getattr(self, k)) for k in self._STATE}

    def set_state(self, st):
        for k in self._STATE:
            getattr(self, k)[...] = st[f"bonds_{k}"]
        self._graphs = None
