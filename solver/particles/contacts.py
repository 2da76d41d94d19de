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
pseudo-inverse is computed once per shape, loads are rotated into the body frame, multiplied
and rotated back (:class:`ContactSplitter`). Torque rows and couple unknowns are scaled by
``1/a`` so that the least-squares weighting is dimensionally consistent and independent of ``a``;
the residual is then in force units.
"""
from typing import NamedTuple

import numpy as np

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
    """Result of :meth:`ContactSplitter.split` for ``N`` agglomerates with ``nc`` contacts each.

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


class ContactSplitter:
    """Constant body-frame contact system of one agglomerate kind, and its solution.

    Attributes: ``kind``, ``a``, ``n`` (spheres), ``pairs`` (nc, 2), ``nhat`` (nc, 3) body-frame
    unit vectors i -> j, ``couple_basis`` (nc, 3, k) body-frame directions of the couple unknowns
    of each contact (k = 3 doublet, 1 triplet: ``N x n_ij``, 0 quadruplet), ``A`` (6n, 3nc + k nc)
    the scaled balance matrix (rows: forces on spheres 0..n-1, then their torques / a; columns:
    contact forces, then couples / a), ``rank`` of ``A``, and ``S`` (3nc + k nc, 6n) its solution
    operator (the pseudo-inverse; for the doublet the direct left inverse that reads sphere 0).
    """

    def __init__(self, kind, a):
        if kind not in KINDS:
            raise ValueError(f"unknown agglomerate kind {kind!r}")
        self.kind = kind
        self.a = float(a)
        d, pairs = shape(kind, 1.0)  # unit radius: the scaled system does not depend on a
        self.n = len(d)
        self.pairs = pairs
        nc = len(pairs)
        self.nc = nc
        nh = d[pairs[:, 1]] - d[pairs[:, 0]] if nc else np.zeros((0, 3))
        if nc:
            nh /= np.linalg.norm(nh, axis=1, keepdims=True)
        self.nhat = nh
        if kind == "doublet":
            basis = np.eye(3)[None]
        elif kind == "triplet":
            N = np.cross(d[1] - d[0], d[2] - d[0])
            N /= np.linalg.norm(N)
            self.plane_normal = N
            bend = np.cross(N, nh)  # in the plane of centres, perpendicular to each bond
            basis = (bend / np.linalg.norm(bend, axis=1, keepdims=True))[:, :, None]
        else:
            basis = np.zeros((nc, 3, 0))
        self.couple_basis = basis
        k = basis.shape[2]
        n = self.n
        A = np.zeros((6 * n, 3 * nc + k * nc))
        for c, (i, j) in enumerate(pairs):
            force_columns(A, n, c, i, j, nh[c])
            tc = slice(3 * nc + k * c, 3 * nc + k * c + k)
            A[3 * n + 3 * i:3 * n + 3 * i + 3, tc] += basis[c]
            A[3 * n + 3 * j:3 * n + 3 * j + 3, tc] -= basis[c]
        self.A = A
        if kind == "doublet":
            S = np.zeros((6, 12))
            S[0:3, 0:3] = np.eye(3)  # f_01 = F_c,0
            S[3:6, 6:9] = np.eye(3)  # t_01 / a = T_c,0 / a - n_01 x F_c,0
            S[3:6, 0:3] = -_skew(nh[0])
        elif nc:
            S = np.linalg.pinv(A)
        else:
            S = np.zeros((0, 6 * n))
        self.S = S
        self.rank = int(np.linalg.matrix_rank(A)) if A.size else 0

    def _rhs(self, R, Fc, Tc):
        return body_rhs(R, Fc, Tc, self.a)

    def split(self, q, Fc, Tc):
        """Split per-sphere contact loads into loads per contact point.

        ``q`` (N, 4) orientations; ``Fc``, ``Tc`` (N, n, 3) world-frame ``F_c,i`` and ``T_c,i``
        of eq. 4 with the spheres in body order. Returns :class:`ContactLoads`.
        """
        Fc = np.asarray(Fc, dtype=np.float64)
        Tc = np.asarray(Tc, dtype=np.float64)
        N, nc = Fc.shape[0], self.nc
        R = quat_to_matrix(np.asarray(q, dtype=np.float64).reshape(N, 4))
        b = self._rhs(R, Fc, Tc)
        u = b @ self.S.T
        fb = u[:, :3 * nc].reshape(N, nc, 3)
        k = self.couple_basis.shape[2]
        tb = self.a * np.einsum("cik,ack->aci", self.couple_basis, u[:, 3 * nc:].reshape(N, nc, k))
        resid = np.linalg.norm(u @ self.A.T - b, axis=1)
        return world_loads(R, fb, tb, self.nhat, resid)

    def recombine(self, q, force, torque):
        """Per-sphere ``(F_c,i, T_c,i)`` (N, n, 3) from per-contact forces and couples (world)."""
        return recombine(q, self.nhat, self.pairs, self.n, self.a, force, torque)


_SPLITTERS = {}


def splitter(kind, a):
    """Cached :class:`ContactSplitter` for ``(kind, a)``."""
    key = (kind, float(a))
    if key not in _SPLITTERS:
        _SPLITTERS[key] = ContactSplitter(kind, a)
    return _SPLITTERS[key]


def split_contacts(kind, a, q, Fc, Tc):
    """Shortcut for ``splitter(kind, a).split(q, Fc, Tc)``."""
    return splitter(kind, a).split(q, Fc, Tc)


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
        per_kind[kind] = (sel, split_contacts(kind, bodies.a, bodies.q[sel], Fc[idx], Tc[idx]))
    return Fc, Tc, per_kind

