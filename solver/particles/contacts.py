"""Forces and torques that keep each primary sphere attached to its agglomerate.

Per sphere (eqs 3-4 of the seed)
--------------------------------
A sphere of a rigid agglomerate moves with
``dv_i/dt = dv_a/dt + dw_a/dt x (r_i - r_a) + w_a x (w_a x (r_i - r_a))`` and ``dw_i/dt = dw_a/dt``
(eq. 3). The load its neighbours exert on it is what is missing from the applied load ``F_i``,
``T_i`` (hydrodynamic + lubrication + soft-sphere, all contributions) to produce that motion
(eq. 4): ``F_c,i = m0 dv_i/dt - F_i`` and ``T_c,i = I0 dw_a/dt - T_i``, the torque taken about the
centre of sphere i. With the accelerations of Euler's equations
(:func:`solver.particles.rigid.accelerations`) the set ``{F_c,i, T_c,i}`` has zero net force and zero net
moment about the centre of mass, as internal loads must.

Per contact point (Appendix of the seed)
----------------------------------------
Sign convention: the load of contact ``(i, j)`` (a row of ``pairs`` from
:func:`solver.particles.rigid.shape`) is the force ``f_ij`` and couple ``t_ij`` that sphere j exerts on
sphere i at the contact point ``r_i + a n_ij``, ``n_ij`` the unit vector from i to j; sphere j
receives ``-f_ij`` and ``-t_ij``. Hence

    F_c,i = sum_j f_ij,   T_c,i = sum_j [t_ij + a n_ij x f_ij],

where both spheres of a contact get the same moment ``a n_ij x f_ij`` from the force pair.
The normal force is ``F_n = f_ij . n_ij``; **tensile is positive** (a bond that pulls sphere i
back towards j when the flow pulls i away gives ``f_ij`` along ``+n_ij``).

* doublet: one contact, found directly from sphere 0: ``f_01 = F_c,0`` and
  ``t_01 = T_c,0 - a n_01 x F_c,0`` (the couple at the contact point; ``T_c,0`` itself, the torque
  about the sphere centre, stays available from eq. 4).
* triplet: contacts A (0,1), B (1,2), C (2,0). The seed keeps only the bending couple whose axis
  lies in the plane of centres, and drops torsion (axis along the bond) and bending about the
  plane normal ``N``. So ``t_X = tau_X b_X`` with ``b_X = N x n_X``, the in-plane direction normal
  to bond X. 18 balance equations of rank 12 in 12 unknowns (9 force components, 3 ``tau_X``);
  solved by least squares, which is exact when the loads are in equilibrium.
  Note: restricting the couples to the plane normal instead (``t_X = tau_X N``) gives a singular
  system of rank 9: in the plane, three bonds carrying axial force, shear and a moment about
  ``N`` are statically indeterminate, while the out-of-plane forces could not balance in-plane
  sphere torques. That reading was rejected for this reason.
* quadruplet: six contact forces, no couples: 24 equations, rank 18, 18 unknowns, least squares.

The contact geometry is rigid, so in the body frame the system matrix is constant: its
solution operator is computed once per bond graph, loads are rotated into the body frame,
multiplied and rotated back (:class:`GraphSplitter`, one for every bond graph: the intact
doublet, triplet and quadruplet and every fragment of a broken agglomerate, a connected subgraph
of its parent's contact graph). Torque rows and couple unknowns are scaled by ``1/a`` so that the
least-squares weighting is dimensionally consistent and independent of ``a``; the residual is
then in force units. The geometry is given in units of ``a`` (touching spheres 2 apart).

Bond graphs of 1-4 spheres
--------------------------

Closure: the unknowns of each bond (generalising the Appendix of the seed)
-----------------------------------------------------------------------------
A bond is a *bridge* when it lies on no cycle of the graph (removing it disconnects the graph),
otherwise a *cycle bond*. The rule, applied in order:

1. A bridge carries a full force and a full couple (6 unknowns). Cutting it splits the body in two,
   and the statics of either side fixes its load: it is statically determinate, the doublet's
   closure of the Appendix of the seed (``f_01 = F_c,0``, ``t_01 = T_c,0 - a n_01 x F_c,0``).
2. A cycle bond carries a full force and, for each triangle of the graph it belongs to, one couple
   along that triangle's in-plane bending direction ``N x n_ij`` (``N`` the triangle's plane
   normal): the triplet's closure of the Appendix of the seed (torsion and bending about ``N``
   dropped). A bond shared by two triangles (K4 minus one bond) thus gets two bending couples,
   both normal to the bond (no torsion).
   Exception: in the complete tetrahedron (4 spheres, all 6 bonds) the bonds carry forces only,
   the quadruplet's closure of the Appendix of the seed.
3. If these unknowns cannot balance every equilibrium load (``rank A < 6n - 6``), full couples
   replace the partial ones, first on the cycle bonds that belong to no triangle, then, if still
   short, on every cycle bond. With full loads on every bond ``rank A = 6n - 6`` for any connected
   graph (a spanning tree already reaches it), so the escalation always ends.

For up to four spheres only the 4-cycle C4 (a skew quadrilateral of the tetrahedron, no triangle)
reaches step 3: its forces alone give rank 12 < 18, with full couples rank 18 in 24 unknowns.
Ranks found: trees ``6n - 6`` in ``6n - 6`` unknowns; triangle 12/12 (the triplet); triangle plus a
pendant sphere 18/18; K4 minus one bond 18 in 21; K4 18/18 (the quadruplet); C4 18 in 24.

Solution: on a tree (every bond a bridge) the solution operator ``S`` is the cut statics, each
bridge read from sphere i's side (for the doublet the Appendix's ``f_01 = F_c,0``,
``t_01 = T_c,0 - a n_01 x F_c,0``, exactly); otherwise ``S`` is the pseudo-inverse of ``A``: the
minimum-norm least-squares solution, exact when the loads are in equilibrium, except where the
graph has more unknowns than rank (K4 minus one bond, C4): there the couples carry only what the
bond forces cannot ("couples last"), so that a failure of an unloaded bond changes no other
bond's load (the minimum-norm split moves them by a median 26 % of the largest:
docs/notes/2026-12-24-closure.md). Both ``A`` and
``S`` are constant in the body frame and computed once per graph (:func:`splitter` for the intact
shapes, :func:`graph_splitter` for fragments, keyed by their exact geometry); loads are rotated
into the body frame and back.
"""
from typing import NamedTuple

import numpy as np

from .neighbours import components
from .rigid import KINDS, NSPHERES, quat_to_matrix, shape


def sphere_contact_loads(Fi, Ti, arm, agg, dvdt, dwdt, omega, m0, I0):
    """Eqs 3-4: load ``(F_c,i, T_c,i)`` (nsph, 3) that the rest of the agglomerate exerts on i.

    ``Fi``, ``Ti``: applied force and torque (about the sphere centre) per sphere (nsph, 3);
    ``arm = r_i - r_a`` (nsph, 3); ``agg`` (nsph,) agglomerate index; ``dvdt``, ``dwdt``,
    ``omega``: (N, 3) world-frame accelerations and angular velocity of the agglomerates;
    ``m0``, ``I0``: mass and moment of inertia of one sphere.
    """
    Fi = np.asarray(Fi, dtype=np.float64)
    Ti = np.asarray(Ti, dtype=np.float64)
    arm = np.asarray(arm, dtype=np.float64)
    w = np.asarray(omega, dtype=np.float64)[agg]
    al = np.asarray(dwdt, dtype=np.float64)[agg]
    acc = np.asarray(dvdt, dtype=np.float64)[agg]
    acc = acc + np.cross(al, arm) + np.cross(w, np.cross(w, arm))
    return m0 * acc - Fi, I0 * al - Ti


def _skew(n):
    return np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])


class ContactLoads(NamedTuple):
    """Result of :meth:`GraphSplitter.split` for ``N`` agglomerates with ``nc`` contacts each.

    force (N, nc, 3): force on sphere i by sphere j at contact (i, j), world frame.
    torque (N, nc, 3): couple on sphere i by sphere j at the contact point, world frame.
    normal (N, nc): ``force . nhat``, tensile positive.
    nhat (N, nc, 3): unit vector from sphere i to sphere j, world frame.
    residual (N,): Euclidean norm of the misfit of the balance equations (torque rows divided by
    ``a``), force units; zero up to round-off for loads in equilibrium.
    """

    force: np.ndarray
    torque: np.ndarray
    normal: np.ndarray
    nhat: np.ndarray
    residual: np.ndarray


def force_columns(A, n, c, i, j, nhat):
    """Add the columns of the force of contact ``c`` = (i, j) to the scaled balance matrix ``A``
    of ``n`` spheres: +f on sphere i, -f on j, and the moment ``a n_ij x f_ij`` on both (a = 1 in
    the torque rows scaled by 1/a)."""
    fc = slice(3 * c, 3 * c + 3)
    A[3 * i:3 * i + 3, fc] += np.eye(3)
    A[3 * j:3 * j + 3, fc] -= np.eye(3)
    mom = _skew(nhat)
    A[3 * n + 3 * i:3 * n + 3 * i + 3, fc] += mom
    A[3 * n + 3 * j:3 * n + 3 * j + 3, fc] += mom


def body_rhs(R, Fc, Tc, a):
    """Right-hand side (N, 6n) of the scaled balance equations: per-sphere loads ``Fc``, ``Tc``
    (N, n, 3, world) in the body frames ``R`` (N, 3, 3), forces then torques / a."""
    Fb = np.einsum("aji,akj->aki", R, Fc)  # R^T F per sphere
    Tb = np.einsum("aji,akj->aki", R, Tc) / a
    N = Fc.shape[0]
    return np.concatenate([Fb.reshape(N, -1), Tb.reshape(N, -1)], axis=1)


def world_loads(R, fb, tb, nhat, residual):
    """:class:`ContactLoads` in the world frame from body-frame per-contact forces ``fb`` and
    couples ``tb`` (N, nc, 3), rotations ``R`` (N, 3, 3) and body-frame normals ``nhat`` (nc, 3)."""
    return ContactLoads(
        force=np.einsum("aij,acj->aci", R, fb),
        torque=np.einsum("aij,acj->aci", R, tb),
        normal=np.einsum("aci,ci->ac", fb, nhat),
        nhat=np.einsum("aij,cj->aci", R, nhat),
        residual=residual,
    )


def recombine(q, nhat, pairs, n, a, force, torque):
    """Per-sphere ``(F_c,i, T_c,i)`` (N, n, 3) from per-contact forces and couples (world, (N, nc,
    3)) of contacts ``pairs`` with body-frame normals ``nhat``: ``F_c,i = sum_j f_ij``,
    ``T_c,i = sum_j [t_ij + a n_ij x f_ij]`` (the Appendix sign convention, module docstring)."""
    nc = len(pairs)
    force = np.asarray(force, dtype=np.float64).reshape(-1, nc, 3)
    torque = np.asarray(torque, dtype=np.float64).reshape(-1, nc, 3)
    N = force.shape[0]
    R = quat_to_matrix(np.asarray(q, dtype=np.float64).reshape(N, 4))
    nh = np.einsum("aij,cj->aci", R, nhat)
    Fc = np.zeros((N, n, 3))
    Tc = np.zeros((N, n, 3))
    mom = a * np.cross(nh, force)
    for c, (i, j) in enumerate(pairs):
        Fc[:, i] += force[:, c]
        Fc[:, j] -= force[:, c]
        Tc[:, i] += torque[:, c] + mom[:, c]
        Tc[:, j] += -torque[:, c] + mom[:, c]
    return Fc, Tc


BRIDGE = "bridge"            # full force + full couple (doublet closure)
BEND = "bend"                # force + one in-plane bending couple per triangle (triplet closure)
FORCE = "force"              # force only (quadruplet closure)
CYCLE_FULL = "cycle-full"    # cycle bond escalated to force + full couple (step 3)


def _connected(n, edges):
    """Whether the graph on ``n`` vertices with undirected ``edges`` is connected."""
    return n <= 1 or len(components(n, edges)) == 1


def _side(n, edges, c):
    """Vertices reachable from ``edges[c][0]`` without using edge ``c`` (sorted list)."""
    rest = [e for k, e in enumerate(edges) if k != c]
    part = next(p for p in components(n, rest) if edges[c][0] in p)
    return [int(v) for v in part]


class GraphSplitter:
    """Split of per-sphere contact loads into per-bond loads for one connected bond graph.

    ``offsets`` (n, 3): sphere centres in the body frame in units of ``a`` (any origin);
    ``bonds`` (nb, 2): local sphere indices ``(i, j)`` in the order given (force of j on i,
    normal i -> j); ``a``: sphere radius (it scales the torque rows and couples). Bonded spheres
    must be 2 apart (relative tolerance 1e-6).

    Attributes: ``a``, ``offsets`` (units of a), ``n``, ``nc`` (= nb), ``pairs`` (nb, 2), ``nhat`` (nb, 3) body-frame unit vectors i -> j,
    ``A`` (6n, 3nb + ncouple) scaled balance matrix, ``S`` (3nb + ncouple, 6n) solution operator,
    ``rank``. The closure: ``bridge`` (nb,) bool, ``triangles`` (list of sorted sphere triples),
    ``closure`` (nb,) labels (:data:`BRIDGE`, :data:`BEND`, :data:`FORCE`, :data:`CYCLE_FULL`),
    ``ncouple`` (nb,) couple unknowns per bond, ``couple_basis`` list of (3, k_c) body-frame unit
    directions of the couple unknowns of each bond, ``couple_start`` (nb,) their first column
    offset after the 3nb force columns, ``sides`` (nb,) for bridges the sorted spheres on i's side
    (None for cycle bonds).
    """

    def __init__(self, offsets, bonds, a):
        self.a = float(a)
        d = np.array(offsets, dtype=np.float64).reshape(-1, 3)
        n = len(d)
        if n < 1:
            raise ValueError("a bond graph needs at least one sphere")
        pairs = np.array(bonds, dtype=np.int64).reshape(-1, 2)
        nb = len(pairs)
        if nb and (pairs.min() < 0 or pairs.max() >= n):
            raise ValueError("bond index out of range")
        if np.any(pairs[:, 0] == pairs[:, 1]):
            raise ValueError("a bond joins a sphere to itself")
        und = {tuple(sorted(map(int, p))) for p in pairs}
        if len(und) != nb:
            raise ValueError("duplicate bond")
        if not _connected(n, [tuple(p) for p in pairs]):
            raise ValueError("the bond graph is not connected")
        self.offsets = d
        self.n, self.nc, self.pairs = n, nb, pairs
        nh = d[pairs[:, 1]] - d[pairs[:, 0]] if nb else np.zeros((0, 3))
        if nb:
            length = np.linalg.norm(nh, axis=1, keepdims=True)
            if not np.allclose(length, 2.0, rtol=1e-6, atol=0.0):
                raise ValueError("bonded spheres must touch (centres 2 apart in units of a)")
            nh = nh / length
        self.nhat = nh

        edges = [tuple(map(int, p)) for p in pairs]
        self.bridge = np.array([not _connected(n, edges[:c] + edges[c + 1:]) for c in range(nb)],
                               dtype=bool)
        self.sides = [_side(n, edges, c) if self.bridge[c] else None for c in range(nb)]
        self.triangles = [t for t in ((i, j, k) for i in range(n) for j in range(i + 1, n)
                                      for k in range(j + 1, n))
                          if {(t[0], t[1]), (t[1], t[2]), (t[0], t[2])} <= und]
        complete_tet = n == 4 and nb == 6

        # steps 1-2 of the closure
        closure, basis = [], []
        for c, (i, j) in enumerate(edges):
            if self.bridge[c]:
                closure.append(BRIDGE)
                basis.append(np.eye(3))
            elif complete_tet:
                closure.append(FORCE)
                basis.append(np.zeros((3, 0)))
            else:
                dirs = []
                for t in self.triangles:
                    if i in t and j in t:
                        N = np.cross(d[t[1]] - d[t[0]], d[t[2]] - d[t[0]])
                        N /= np.linalg.norm(N)
                        b = np.cross(N, nh[c])
                        dirs.append(b / np.linalg.norm(b))
                closure.append(BEND if dirs else FORCE)
                basis.append(np.array(dirs).T if dirs else np.zeros((3, 0)))
        self._build(closure, basis)
        # step 3: escalate to full couples until every equilibrium load can be balanced
        need = 6 * n - 6
        for stage in ("untriangulated", "all"):
            if self.rank >= need:
                break
            for c in range(nb):
                if self.bridge[c]:
                    continue
                on_triangle = any(edges[c][0] in t and edges[c][1] in t for t in self.triangles)
                if stage == "all" or not on_triangle:
                    closure[c] = CYCLE_FULL
                    basis[c] = np.eye(3)
            self._build(closure, basis)
        if self.rank != need:  # cannot happen for a connected graph
            raise RuntimeError(f"bond system of rank {self.rank}, expected {need}")

        if nb == 0:
            S = np.zeros((0, 6 * n))
        elif self.bridge.all():
            S = self._cut_operator()
        elif self.A.shape[1] > self.rank:
            S = self._couples_last()
        else:
            S = np.linalg.pinv(self.A)
        self.S = S

    def _build(self, closure, basis):
        n, nb, nh = self.n, self.nc, self.nhat
        self.closure = list(closure)
        self.couple_basis = [np.array(b) for b in basis]
        self.ncouple = np.array([b.shape[1] for b in basis], dtype=np.int64)
        self.couple_start = np.concatenate([[0], np.cumsum(self.ncouple)[:-1]]).astype(np.int64) \
            if nb else np.zeros(0, dtype=np.int64)
        nu = 3 * nb + int(self.ncouple.sum())
        A = np.zeros((6 * n, nu))
        # body-frame couple vectors / a of all bonds from the couple unknowns / a
        B = np.zeros((3 * nb, nu - 3 * nb))
        for c, (i, j) in enumerate(self.pairs):
            force_columns(A, n, c, i, j, nh[c])
            k, s = self.ncouple[c], self.couple_start[c]
            tc = slice(3 * nb + s, 3 * nb + s + k)
            A[3 * n + 3 * i:3 * n + 3 * i + 3, tc] += basis[c]
            A[3 * n + 3 * j:3 * n + 3 * j + 3, tc] -= basis[c]
            B[3 * c:3 * c + 3, s:s + k] = basis[c]
        self.A = A
        self._B = B
        self.rank = int(np.linalg.matrix_rank(A)) if A.size else 0

    def _couples_last(self):
        """The solution operator of a graph with more unknowns than rank (K4 minus one bond, C4):
        the bond forces carry what they can, the couples only what the forces cannot,
        ``t = pinv(P A_t) P b``, ``f = pinv(A_f) (b - A_t t)``, ``P = 1 - A_f pinv(A_f)`` (the limit
        of a weighted minimum norm as the couples' weight grows). Unlike the minimum-norm
        pseudo-inverse it is continuous at a failure: a bond that carried no load fails without
        moving the others' loads (docs/notes/2026-12-24-closure.md)."""
        nf = 3 * self.nc
        Af, At = self.A[:, :nf], self.A[:, nf:]
        Pf = np.linalg.pinv(Af)
        P = np.eye(Af.shape[0]) - Af @ Pf
        T = np.linalg.pinv(P @ At, rcond=1e-10) @ P
        return np.vstack([Pf @ (np.eye(Af.shape[0]) - At @ T), T])

    def _cut_operator(self):
        """Statics of i's side of every bridge (a tree: every bond a bridge, full couples)."""
        n, nb = self.n, self.nc
        S = np.zeros((6 * nb, 6 * n))
        d = self.offsets  # scaled positions (units of a): rows T / a, unknowns t / a
        for c, (i, j) in enumerate(self.pairs):
            cp = d[i] + self.nhat[c]  # contact point / a
            s = 3 * nb + int(self.couple_start[c])
            for k in self.sides[c]:
                S[3 * c:3 * c + 3, 3 * k:3 * k + 3] = np.eye(3)  # f = sum F_c,k
                # t / a = sum [T_c,k / a + ((r_k - c) / a) x F_c,k]
                S[s:s + 3, 3 * n + 3 * k:3 * n + 3 * k + 3] = np.eye(3)
                S[s:s + 3, 3 * k:3 * k + 3] = _skew(d[k] - cp)
        return S

    def _rhs(self, R, Fc, Tc):
        return body_rhs(R, Fc, Tc, self.a)

    def split(self, q, Fc, Tc):
        """Split per-sphere contact loads into loads per bond.

        ``q`` (N, 4) body -> world orientations; ``Fc``, ``Tc`` (N, n, 3) world-frame ``F_c,i``
        and ``T_c,i`` of eq. 4 with the spheres in local order. Returns
        :class:`~solver.particles.contacts.ContactLoads` (per bond, in the order of ``bonds``).
        """
        Fc = np.asarray(Fc, dtype=np.float64).reshape(-1, self.n, 3)
        Tc = np.asarray(Tc, dtype=np.float64).reshape(-1, self.n, 3)
        N, nb = Fc.shape[0], self.nc
        R = quat_to_matrix(np.asarray(q, dtype=np.float64).reshape(N, 4))
        b = self._rhs(R, Fc, Tc)
        u = b @ self.S.T
        fb = u[:, :3 * nb].reshape(N, nb, 3)
        tb = self.a * (u[:, 3 * nb:] @ self._B.T).reshape(N, nb, 3)
        resid = np.linalg.norm(u @ self.A.T - b, axis=1)
        return world_loads(R, fb, tb, self.nhat, resid)

    def recombine(self, q, force, torque):
        """Per-sphere ``(F_c,i, T_c,i)`` (N, n, 3) from per-bond forces and couples (world)."""
        return recombine(q, self.nhat, self.pairs, self.n, self.a, force, torque)


_SPLITTERS = {}
_KIND_SPLITTERS = {}


def graph_splitter(offsets, bonds, a):
    """Cached :class:`GraphSplitter` for ``(offsets, bonds, a)``, keyed by the exact bytes of the
    offsets (units of a): a splitter depends on its own geometry only, never on which graph of
    nearly the same shape came first (a resumed run builds the same splitters as the run it
    continues)."""
    d = np.ascontiguousarray(np.asarray(offsets, dtype=np.float64).reshape(-1, 3)) + 0.0  # -0.0 -> 0.0
    key = (d.shape[0], d.tobytes(), tuple(tuple(int(x) for x in p) for p in np.asarray(bonds).reshape(-1, 2)), float(a))
    if key not in _SPLITTERS:
        _SPLITTERS[key] = GraphSplitter(d, bonds, a)
    return _SPLITTERS[key]


def splitter(kind, a):
    """The cached :class:`GraphSplitter` of the intact agglomerate ``kind`` (its contact graph of
    :func:`solver.particles.rigid.shape`) for spheres of radius ``a``."""
    key = (kind, float(a))
    if key not in _KIND_SPLITTERS:
        if kind not in KINDS:
            raise ValueError(f"unknown agglomerate kind {kind!r}")
        d, pairs = shape(kind, 1.0)  # unit radius: the scaled system does not depend on a
        _KIND_SPLITTERS[key] = GraphSplitter(d, pairs, a)
    return _KIND_SPLITTERS[key]


def agglomerate_contacts(bodies, Fi, Ti):
    """Eqs 3-4 and the split per contact for every agglomerate of an ``Agglomerates`` state.

    ``Fi``, ``Ti`` (nsph, 3): all loads on the spheres at the current state (``bodies.arm`` must
    be current). Sets ``bodies.dvdt``, ``bodies.dwdt`` and ``bodies.omega`` from Euler's equations
    for these loads. Returns ``(Fc, Tc, per_kind)``: per-sphere contact loads (nsph, 3) and a dict
    ``kind -> (agglomerate indices (Nk,), ContactLoads)`` for the kinds present that have contacts.
    """
    F, T = bodies.loads(Fi, Ti)
    bodies.accelerations(F, T)
    Fc, Tc = sphere_contact_loads(Fi, Ti, bodies.arm, bodies.agg, bodies.dvdt, bodies.dwdt,
                                  bodies.omega, bodies.m0, bodies.I0)
    per_kind = {}
    for kind in KINDS:
        if NSPHERES[kind] < 2 or not np.any(bodies.kind_id == KINDS.index(kind)):
            continue
        sel, idx = bodies.spheres_of(kind)
        per_kind[kind] = (sel, splitter(kind, bodies.a).split(bodies.q[sel], Fc[idx], Tc[idx]))
    return Fc, Tc, per_kind

