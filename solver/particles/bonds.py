"""Bonds of finite strength: which contact points of the agglomerates still hold, when and how
each failed, and into which rigid bodies an agglomerate falls apart.

Every contact point of an agglomerate (a row of ``suspension.contact_table``) is a bond. Its load
is the per-contact load of the Appendix of the seed at that step (eqs 3-4, split per contact
point; for a body that has lost a bond, the split of its own bond graph,
``solver/particles/bond_split.py``), in the units of F_n* (``mu gamma_w a^2``; couples in
``mu gamma_w a^3``):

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
"""
import numpy as np

#: failure modes; ``mode`` codes are 1 + their index (0: intact)
MODES = ("tensile", "compressive", "tangential", "moment")


def bond_loads(Fn, Fv, Tv, nhat):
    """Per bond (nc,): the load of each mode, ``(F_n, -F_n, |f - F_n n|, |t|)`` -> (4, nc)."""
    Ft = np.linalg.norm(Fv - Fn[:, None] * nhat, axis=1)
    return np.stack([Fn, -Fn, Ft, np.linalg.norm(Tv, axis=1)])


def components(n, edges):
    """Connected components of the graph on nodes 0..n-1 with ``edges`` (k, 2): a list of index
    arrays, each ascending, ordered by their smallest node."""
    label = np.arange(n)

    def root(i):
        while label[i] != i:
            label[i] = label[label[i]]
            i = label[i]
        return i

    for i, j in edges:
        ri, rj = root(int(i)), root(int(j))
        if ri != rj:
            label[max(ri, rj)] = min(ri, rj)
    roots = np.array([root(i) for i in range(n)])
    return [np.flatnonzero(roots == r) for r in np.unique(roots)]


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
        """``[(body, spheres, edges, rows)]`` of the bodies of kind FRAGMENT with an intact bond
        (kept until the next failure)."""
        if self._graphs is None:
            out = []
            for b in np.flatnonzero(bodies.kind_id < 0):
                spheres = bodies.spheres_of_body(b).copy()
                edges, rows = self.graph_of(spheres)
                if rows.size:
                    out.append((int(b), spheres, edges, rows))
            self._graphs = out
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
