"""Per-bond loads of a rigid fragment: any connected bond graph of 1-4 equal touching spheres.

When bonds of an agglomerate fail, each fragment is a rigid body of some of the original spheres,
held by the bonds still intact among them: a connected subgraph of the parent's contact graph
(doublet K2, triangle triplet K3, tetrahedron quadruplet K4, touching spheres ``2a`` apart).
:class:`GraphSplitter` splits the per-sphere contact loads ``F_c,i``, ``T_c,i`` (eq. 4 of the seed,
:func:`solver.particles.contacts.sphere_contact_loads`) of such a fragment into per-bond loads.

Conventions (those of :mod:`solver.particles.contacts`)
-------------------------------------------------------
Bond ``(i, j)`` (a row of ``bonds``, in the order given) carries the force ``f_ij`` and couple
``t_ij`` that sphere j exerts on sphere i at the contact point ``r_i + a n_ij``, ``n_ij`` the unit
vector from i to j; sphere j receives ``-f_ij`` and ``-t_ij``, so
``F_c,i = sum_j f_ij`` and ``T_c,i = sum_j [t_ij + a n_ij x f_ij]``. The normal force
``f_ij . n_ij`` is tensile positive. Rows of the balance matrix ``A``: forces on spheres 0..n-1,
then their torques / a; columns: the bond forces, then the couple unknowns / a.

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
bridge read from sphere i's side (for the doublet exactly the left inverse of ContactSplitter);
otherwise ``S`` is the pseudo-inverse of ``A``: the minimum-norm least-squares solution, exact when
the loads are in equilibrium, as in :class:`solver.particles.contacts.ContactSplitter`. On the
intact doublet, triplet and quadruplet the unknowns, and hence the per-contact loads, are exactly
those of ContactSplitter. Both ``A`` and ``S`` are constant in the body frame and computed once per
graph (:func:`graph_splitter` caches them); loads are rotated into the body frame and back.
"""
import numpy as np

from .contacts import _skew, body_rhs, force_columns, recombine, world_loads
from .rigid import quat_to_matrix

BRIDGE = "bridge"            # full force + full couple (doublet closure)
BEND = "bend"                # force + one in-plane bending couple per triangle (triplet closure)
FORCE = "force"              # force only (quadruplet closure)
CYCLE_FULL = "cycle-full"    # cycle bond escalated to force + full couple (step 3)


def _connected(n, edges):
    """Whether the graph on ``n`` vertices with undirected ``edges`` is connected."""
    if n <= 1:
        return True
    adj = [[] for _ in range(n)]
    for i, j in edges:
        adj[i].append(j)
        adj[j].append(i)
    seen = {0}
    stack = [0]
    while stack:
        for k in adj[stack.pop()]:
            if k not in seen:
                seen.add(k)
                stack.append(k)
    return len(seen) == n


def _side(n, edges, c):
    """Vertices reachable from ``edges[c][0]`` without using edge ``c`` (sorted list)."""
    adj = [[] for _ in range(n)]
    for e, (i, j) in enumerate(edges):
        if e != c:
            adj[i].append(j)
            adj[j].append(i)
    start = edges[c][0]
    seen = {start}
    stack = [start]
    while stack:
        for k in adj[stack.pop()]:
            if k not in seen:
                seen.add(k)
                stack.append(k)
    return sorted(seen)


class GraphSplitter:
    """Split of per-sphere contact loads into per-bond loads for one connected bond graph.

    ``offsets`` (n, 3): sphere centres in the body frame (any origin); ``bonds`` (nb, 2): local
    sphere indices ``(i, j)`` in the order given (force of j on i, normal i -> j); ``a``: sphere
    radius. Bonded spheres must be ``2a`` apart (relative tolerance 1e-6).

    Attributes (as :class:`~solver.particles.contacts.ContactSplitter`): ``a``, ``offsets``,
    ``n``, ``nc`` (= nb), ``pairs`` (nb, 2), ``nhat`` (nb, 3) body-frame unit vectors i -> j,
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
            if not np.allclose(length, 2.0 * self.a, rtol=1e-6, atol=0.0):
                raise ValueError("bonded spheres must touch (centres 2a apart)")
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

    def _cut_operator(self):
        """Statics of i's side of every bridge (a tree: every bond a bridge, full couples)."""
        n, nb = self.n, self.nc
        S = np.zeros((6 * nb, 6 * n))
        d = self.offsets / self.a  # scaled positions: rows T / a, unknowns t / a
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


def graph_key(offsets, bonds, a):
    """Hashable key of a bond graph: offsets rounded to 1e-12 (bytes), bonds tuple, ``a``."""
    d = np.round(np.asarray(offsets, dtype=np.float64).reshape(-1, 3), 12) + 0.0  # -0.0 -> 0.0
    b = tuple(tuple(int(x) for x in p) for p in np.asarray(bonds, dtype=np.int64).reshape(-1, 2))
    return (d.shape[0], d.tobytes(), b, float(a))


def graph_splitter(offsets, bonds, a):
    """Cached :class:`GraphSplitter` for ``(offsets, bonds, a)`` (see :func:`graph_key`)."""
    key = graph_key(offsets, bonds, a)
    if key not in _SPLITTERS:
        _SPLITTERS[key] = GraphSplitter(offsets, bonds, a)
    return _SPLITTERS[key]


def fragment_contacts(bodies, bonds, Fc, Tc, Fn, Fv, Tv):
    """The Appendix split over each body's own bond graph for the bodies of kind ``FRAGMENT``
    (parts of a broken agglomerate, or agglomerates that have lost a bond;
    ``bond_split.GraphSplitter``), written into the rows of their intact bonds of ``Fn`` (nc,),
    ``Fv``, ``Tv`` (nc, 3); the rows of broken bonds are set to NaN. ``Fc``, ``Tc`` (nsph, 3):
    eq. 4 per sphere (:func:`agglomerate_contacts`). Returns the largest residual (force units)."""
    broken = ~bonds.intact
    Fn[broken] = np.nan
    Fv[broken] = np.nan
    Tv[broken] = np.nan
    resid = 0.0
    groups = {}
    for b, spheres, edges, rows in bonds.fragment_graphs(bodies):
        sp = graph_splitter(bodies.body[spheres], edges, bodies.a)
        groups.setdefault(id(sp), (sp, []))[1].append((b, spheres, rows))
    for sp, members in groups.values():
        bs = np.array([m[0] for m in members])
        sph = np.stack([m[1] for m in members])
        cl = sp.split(bodies.q[bs], Fc[sph], Tc[sph])
        for k, (_, _, rows) in enumerate(members):
            Fn[rows] = cl.normal[k]
            Fv[rows] = cl.force[k]
            Tv[rows] = cl.torque[k]
        resid = max(resid, float(cl.residual.max()))
    return resid
