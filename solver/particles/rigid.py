"""Rigid agglomerates of equal touching spheres: shapes, inertia, Newton-Euler motion (eqs A1 and 2
of the seed); the orientation algebra lives in ``quaternions`` (its names are re-exported here).

Conventions
-----------
* float64 throughout; sphere and agglomerate indices are int64.
* An orientation is a unit quaternion ``q = (w, x, y, z)``. ``R(q)`` maps body-frame vectors to the
  world frame: ``r_world = R(q) @ d_body``.
* Body frames are principal frames: the body inertia tensor is diagonal, ``Ib = (I1, I2, I3)``.
  :func:`shape` builds the four agglomerate types that way; :func:`principal_frame` turns any
  other cluster of spheres into one.
* The body axis used to orient an agglomerate (:data:`BODY_AXIS`, body ``z``) is the line of
  centres of a doublet, the normal of the plane of centres of a triplet and the line from the
  centre of mass to sphere 0 of a quadruplet.
* Many agglomerates are held as plain arrays (structure of arrays), ``N`` agglomerates and
  ``nsph`` spheres in all::

      x  (N, 3)   centre of mass, world frame
      v  (N, 3)   velocity of the centre of mass
      q  (N, 4)   orientation quaternion
      L  (N, 3)   angular momentum about the centre of mass, world frame
      m  (N,)     mass n * m0
      Ib (N, 3)   principal moments of inertia (body frame), eq. A1 of the seed
      body (nsph, 3)  sphere offsets from the centre of mass, body frame
      agg  (nsph,)    agglomerate (body) index of each sphere (int64); the spheres of body a are
                      ``order[first[a]:first[a + 1]]`` (``order`` is the identity, and the spheres
                      of one agglomerate contiguous, until an agglomerate breaks: ``split``)
      parent (N,)     the agglomerate of the initial packing that each body is (a part of)

* Periodicity in x: when a period ``Lx > 0`` is given, the centre of mass is wrapped into
  ``[0, Lx)``. Sphere centres are always ``x_a + R d_i`` and may therefore lie slightly outside
  ``[0, Lx)``; whoever maps them to the grid must wrap them (lever arms ``r_i - r_a`` never need a
  minimum-image correction because they are built from the body offsets).

Equation of motion (eq. 2 of the seed, with the torque sign fixed)
-------------------------------------------------------------------
``n m0 dv_a/dt = sum_i F_i`` and ``dL_a/dt = sum_i [T_i + (r_i - r_a) x F_i]``, ``L_a = I_a w_a``.
The seed prints the moment as ``F_i x (r_i - r_a)``; the physical moment about the centre of mass
is ``(r_i - r_a) x F_i``, which is what is used here (physics sheet, section 0 item 2).

Time integration
----------------
:func:`advance` is a kick-drift-kick splitting: half a kick of ``v`` and of the world-frame ``L``
with the given force and torque, a torque-free drift, and a second half kick. The torque-free
drift of the orientation splits the free rigid-body Hamiltonian into a symmetric-top part, solved
exactly (rotation about the fixed world ``L``), and principal-axis corrections, each an exact
rotation about one body axis (a splitting in the spirit of Dullweber, Leimkuhler & McLachlan 1997
and of Touma & Wisdom 1994; see :func:`drift`). For the four agglomerate kinds, all symmetric tops
or isotropic, the torque-free drift is the exact free rotation. The drift never touches the
world-frame ``L``, so a torque-free body keeps ``L`` to the last bit. For an asymmetric body the
scheme is symplectic and time reversible, and the kinetic energy error is O((w h)^2), bounded,
without drift. With a constant force and torque, momentum and angular momentum grow exactly by
``F t`` and ``T t``. For loads that depend on the positions, call :func:`kick` (h/2),
:func:`drift` (h), evaluate the loads again, :func:`kick` (h/2): that is velocity Verlet, second
order; :func:`advance` holds the loads over the step (first order in their variation).
"""
from dataclasses import dataclass, field

import numpy as np

from .. import jit
from .quaternions import (BODY_AXIS, matrix_to_quat, qmul_right, quat_exp, quat_from_axis,  # noqa: F401
                          quat_integrate, quat_mul, quat_to_matrix, random_orientation, rotmat)

KINDS = ("sphere", "doublet", "triplet", "quadruplet")
#: kind of a body of a broken agglomerate, or of one that has lost a bond (kind_id -1)
FRAGMENT = "fragment"
NSPHERES = {"sphere": 1, "doublet": 2, "triplet": 3, "quadruplet": 4}

# ---------------------------------------------------------------------------------------------
# shapes and inertia
# ---------------------------------------------------------------------------------------------
def shape(kind, a):
    """Body-frame sphere offsets from the centre of mass and the contact pairs of one agglomerate.

    Spheres have radius ``a`` and touching neighbours sit ``2a`` apart.

    Returns
    -------
    offsets : (n, 3) float64
        ``sphere``: the origin. ``doublet``: ``(0, 0, -a)`` and ``(0, 0, +a)``. ``triplet``: an
        equilateral triangle of side ``2a`` in the body ``xy`` plane, sphere 0 on the ``+x`` axis,
        spheres 1 and 2 at +120 and +240 degrees. ``quadruplet``: a regular tetrahedron of edge
        ``2a``, sphere 0 on the ``+z`` axis, spheres 1-3 below it at 0, 120 and 240 degrees.
        All are principal frames.
    pairs : (ncontact, 2) int64
        ``doublet``: (0, 1). ``triplet``: (0, 1), (1, 2), (2, 0), i.e. contacts A, B and C of the
        physics sheet (the third pair is written (2, 0), not (0, 2), so that its force is the one
        sphere 0 exerts on sphere 2 as for contact C). ``quadruplet``: the six pairs
        (0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3). ``sphere``: none.
    """
    a = float(a)
    if kind == "sphere":
        d = np.zeros((1, 3))
        pairs = np.zeros((0, 2), dtype=np.int64)
    elif kind == "doublet":
        d = np.array([[0.0, 0.0, -a], [0.0, 0.0, a]])
        pairs = np.array([[0, 1]], dtype=np.int64)
    elif kind == "triplet":
        rc = 2.0 * a / np.sqrt(3.0)
        ang = np.array([0.0, 2.0, 4.0]) * np.pi / 3.0
        d = np.stack([rc * np.cos(ang), rc * np.sin(ang), np.zeros(3)], axis=1)
        pairs = np.array([[0, 1], [1, 2], [2, 0]], dtype=np.int64)
    elif kind == "quadruplet":
        rc = a * np.sqrt(1.5)
        rho = rc * 2.0 * np.sqrt(2.0) / 3.0
        ang = np.array([0.0, 2.0, 4.0]) * np.pi / 3.0
        low = np.stack([rho * np.cos(ang), rho * np.sin(ang), np.full(3, -rc / 3.0)], axis=1)
        d = np.vstack([[0.0, 0.0, rc], low])
        pairs = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)
    else:
        raise ValueError(f"unknown agglomerate kind {kind!r}; expected one of {KINDS}")
    d = d - d.mean(axis=0)  # exact centre of mass (equal spheres)
    return d, pairs


def sphere_mass(a, rho_s):
    """Mass of one primary sphere, ``m0 = rho_s (4 pi / 3) a^3``."""
    return float(rho_s) * 4.0 * np.pi / 3.0 * float(a) ** 3


def sphere_inertia(a, rho_s):
    """Moment of inertia of one primary sphere about its centre, ``I0 = (2/5) m0 a^2``."""
    return 0.4 * sphere_mass(a, rho_s) * float(a) ** 2


def inertia_tensor(offsets, m0, I0):
    """Inertia tensor about the centre of mass, eq. A1 of the seed.

    ``I_a = sum_i [I0 * 1 + m0 (|D_i|^2 * 1 - D_i D_i^T)]`` with ``D_i = r_i - r_a``.

    ``offsets`` has shape ``(..., n, 3)``: body-frame offsets give the body tensor, world-frame
    lever arms give the world tensor. The offsets must be measured from the centre of mass
    (for equal spheres, their mean must be zero) for this to be the tensor of eq. 2.
    Returns shape ``(..., 3, 3)``.
    """
    d = np.asarray(offsets, dtype=np.float64)
    n = d.shape[-2]
    d2 = np.einsum("...ik,...ik->...", d, d)
    outer = np.einsum("...ij,...ik->...jk", d, d)
    eye = np.eye(3)
    return (n * I0 + m0 * d2)[..., None, None] * eye - m0 * outer


def principal_frame(offsets, m0, I0):
    """Rotate an arbitrary cluster of equal spheres into its principal frame.

    Returns ``(offsets_principal (n,3), moments (3,), Rp (3,3))`` with the offsets recentred on
    the centre of mass and ``offsets_centred = offsets_principal @ Rp.T`` (``Rp`` is a proper
    rotation whose columns are the principal axes).
    """
    d = np.asarray(offsets, dtype=np.float64)
    d = d - d.mean(axis=0)
    mom, vec = np.linalg.eigh(inertia_tensor(d, m0, I0))
    if np.linalg.det(vec) < 0.0:
        vec[:, 2] = -vec[:, 2]
    return d @ vec, mom, vec


def euler_angular_acceleration(I_world, omega, torque):
    """Angular acceleration of a rigid body with a turning inertia tensor (Euler, world frame).

    ``dw/dt = I^-1 (T - w x (I w))``, shapes ``(..., 3, 3)``, ``(..., 3)``, ``(..., 3)``.
    It follows from ``dL/dt = T`` with ``L = I w`` and ``dI/dt = [w]x I - I [w]x``.
    """
    I_world = np.asarray(I_world, dtype=np.float64)
    omega = np.asarray(omega, dtype=np.float64)
    Lw = np.einsum("...ij,...j->...i", I_world, omega)
    rhs = np.asarray(torque, dtype=np.float64) - np.cross(omega, Lw)
    return np.linalg.solve(I_world, rhs[..., None])[..., 0]


# ---------------------------------------------------------------------------------------------
# numba kernels (float64 arrays, int64 indices, scalars as float64)
# ---------------------------------------------------------------------------------------------
@jit.kernel
def kick(v, L, m, F, T, h):
    """``v += F h / m`` and ``L += T h`` (world frame) for all agglomerates, in place."""
    for a in range(v.shape[0]):
        im = h / m[a]
        for k in range(3):
            v[a, k] += F[a, k] * im
            L[a, k] += T[a, k] * h


@jit.kernel
def drift(x, v, q, L, Ib, h, Lx):
    """Force- and torque-free motion over ``h``, in place.

    ``x += v h``, wrapped into ``[0, Lx)`` in x when ``Lx > 0``. The orientation follows the free
    rotation, split as ``H = |L|^2 / (2 I_r) + sum_{k != r} (1/I_k - 1/I_r) Lb_k^2 / 2``
    (symmetric-top splitting). The first part is a rotation about the fixed world ``L`` at rate
    ``|L| / I_r``; it commutes with the others and is applied exactly. The two remaining parts are
    exact rotations about body axes ``j`` and ``k``, composed as j(h/2) k(h) j(h/2). ``r`` is picked
    per agglomerate to make ``|(1/I_j - 1/I_r)(1/I_k - 1/I_r)|`` smallest: for a symmetric top
    (doublet, triplet) or an isotropic body (sphere, quadruplet) that product is zero and the drift
    is the exact free rotation; for an asymmetric body the error is O(h^2) and bounded.
    ``L`` (world frame) is constant in a free rotation and is left unchanged.
    """
    R = np.empty((3, 3))
    Lb = np.empty(3)
    for a in range(x.shape[0]):
        for k in range(3):
            x[a, k] += v[a, k] * h
        if Lx > 0.0:
            x[a, 0] -= Lx * np.floor(x[a, 0] / Lx)
            if x[a, 0] >= Lx:  # x = -tiny wraps to Lx after rounding
                x[a, 0] -= Lx
        w0, w1, w2, w3 = q[a, 0], q[a, 1], q[a, 2], q[a, 3]
        rotmat(w0, w1, w2, w3, R)
        for k in range(3):
            Lb[k] = R[0, k] * L[a, 0] + R[1, k] * L[a, 1] + R[2, k] * L[a, 2]
        r = 0
        pmin = np.inf
        for rr in range(3):
            cr = 1.0 / Ib[a, rr]
            pr = abs((1.0 / Ib[a, (rr + 1) % 3] - cr) * (1.0 / Ib[a, (rr + 2) % 3] - cr))
            if pr < pmin:
                pmin = pr
                r = rr
        cr = 1.0 / Ib[a, r]
        for sub in range(3):
            ax = (r + 1) % 3 if sub != 1 else (r + 2) % 3
            frac = 0.5 if sub != 1 else 1.0
            th = (1.0 / Ib[a, ax] - cr) * Lb[ax] * h * frac
            if th == 0.0:
                continue
            sh = np.sin(0.5 * th)
            w0, w1, w2, w3 = qmul_right(w0, w1, w2, w3, np.cos(0.5 * th),
                                         sh if ax == 0 else 0.0, sh if ax == 1 else 0.0,
                                         sh if ax == 2 else 0.0)
            # body components of the fixed world L turn by -th about e_ax
            i = (ax + 1) % 3
            j = (ax + 2) % 3
            ct = np.cos(th)
            st = np.sin(th)
            li = Lb[i]
            lj = Lb[j]
            Lb[i] = ct * li + st * lj
            Lb[j] = -st * li + ct * lj
        # rotation about L (body components Lb unchanged) by |L| h / I_r
        ln = np.sqrt(Lb[0] * Lb[0] + Lb[1] * Lb[1] + Lb[2] * Lb[2])
        if ln > 0.0:
            phi = ln * h * cr
            sh = np.sin(0.5 * phi) / ln
            w0, w1, w2, w3 = qmul_right(w0, w1, w2, w3, np.cos(0.5 * phi),
                                         sh * Lb[0], sh * Lb[1], sh * Lb[2])
        nrm = 1.0 / np.sqrt(w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3)
        q[a, 0] = w0 * nrm
        q[a, 1] = w1 * nrm
        q[a, 2] = w2 * nrm
        q[a, 3] = w3 * nrm


@jit.kernel
def accelerations(q, L, m, Ib, F, T, dvdt, dwdt, omega):
    """Instantaneous accelerations of all agglomerates under total loads ``F``, ``T`` (N, 3).

    ``dv_a/dt = F / m`` and Euler's equations ``dw_a/dt = I^-1 (T - w x (I w))`` with
    ``I = R diag(Ib) R^T``, ``w = I^-1 L`` (so ``I w = L``). Writes ``dvdt``, ``dwdt`` and
    ``omega`` (N, 3), world frame. These are the accelerations eq. 3 of the seed needs.
    """
    R = np.empty((3, 3))
    Lb = np.empty(3)
    Tb = np.empty(3)
    wb = np.empty(3)
    ab = np.empty(3)
    for a in range(q.shape[0]):
        rotmat(q[a, 0], q[a, 1], q[a, 2], q[a, 3], R)
        for k in range(3):
            Lb[k] = R[0, k] * L[a, 0] + R[1, k] * L[a, 1] + R[2, k] * L[a, 2]
            Tb[k] = R[0, k] * T[a, 0] + R[1, k] * T[a, 1] + R[2, k] * T[a, 2]
            wb[k] = Lb[k] / Ib[a, k]
        ab[0] = (Tb[0] - (wb[1] * Lb[2] - wb[2] * Lb[1])) / Ib[a, 0]
        ab[1] = (Tb[1] - (wb[2] * Lb[0] - wb[0] * Lb[2])) / Ib[a, 1]
        ab[2] = (Tb[2] - (wb[0] * Lb[1] - wb[1] * Lb[0])) / Ib[a, 2]
        for k in range(3):
            dvdt[a, k] = F[a, k] / m[a]
            dwdt[a, k] = R[k, 0] * ab[0] + R[k, 1] * ab[1] + R[k, 2] * ab[2]
            omega[a, k] = R[k, 0] * wb[0] + R[k, 1] * wb[1] + R[k, 2] * wb[2]


@jit.kernel
def advance(x, v, q, L, m, Ib, F, T, dt, Lx, dvdt, dwdt, omega):
    """Advance all agglomerates by ``dt`` under total force ``F`` and torque ``T`` (N, 3), eq. 2.

    ``T`` is the torque about the centre of mass, ``sum_i [T_i + (r_i - r_a) x F_i]`` (the
    physical moment, not the seed's printed ``F_i x (r_i - r_a)``); see :func:`assemble_loads`.
    Kick(dt/2)-drift(dt)-kick(dt/2) with the loads held over the step. Before moving, writes the
    accelerations at the start of the step (the state the loads belong to) into ``dvdt``,
    ``dwdt`` and the angular velocity into ``omega`` (see :func:`accelerations`).
    """
    accelerations(q, L, m, Ib, F, T, dvdt, dwdt, omega)
    h = 0.5 * dt
    kick(v, L, m, F, T, h)
    drift(x, v, q, L, Ib, dt, Lx)
    kick(v, L, m, F, T, h)


@jit.kernel
def sphere_kinematics(x, v, q, L, Ib, body, agg, r, arm, vs, omega):
    """World positions and velocities of all spheres, in place.

    ``arm_i = R(q_a) d_i = r_i - r_a``, ``r_i = x_a + arm_i`` (not wrapped, see module notes),
    ``v_i = v_a + w_a x arm_i`` with ``w_a = I_a^-1 L_a``; also writes ``omega`` (N, 3).
    ``body``, ``r``, ``arm``, ``vs``: (nsph, 3); ``agg``: (nsph,) int64.
    """
    N = x.shape[0]
    Rs = np.empty((N, 3, 3))
    R = np.empty((3, 3))
    wb = np.empty(3)
    for a in range(N):
        rotmat(q[a, 0], q[a, 1], q[a, 2], q[a, 3], R)
        for i in range(3):
            for j in range(3):
                Rs[a, i, j] = R[i, j]
        for k in range(3):
            wb[k] = (R[0, k] * L[a, 0] + R[1, k] * L[a, 1] + R[2, k] * L[a, 2]) / Ib[a, k]
        for i in range(3):
            omega[a, i] = R[i, 0] * wb[0] + R[i, 1] * wb[1] + R[i, 2] * wb[2]
    for s in range(body.shape[0]):
        a = agg[s]
        for i in range(3):
            arm[s, i] = Rs[a, i, 0] * body[s, 0] + Rs[a, i, 1] * body[s, 1] + Rs[a, i, 2] * body[s, 2]
            r[s, i] = x[a, i] + arm[s, i]
        vs[s, 0] = v[a, 0] + omega[a, 1] * arm[s, 2] - omega[a, 2] * arm[s, 1]
        vs[s, 1] = v[a, 1] + omega[a, 2] * arm[s, 0] - omega[a, 0] * arm[s, 2]
        vs[s, 2] = v[a, 2] + omega[a, 0] * arm[s, 1] - omega[a, 1] * arm[s, 0]


@jit.kernel
def assemble_loads(Fi, Ti, arm, agg, F, T):
    """Total force and torque about the centre of mass of each agglomerate, in place.

    ``F_a = sum_i F_i`` and ``T_a = sum_i [T_i + (r_i - r_a) x F_i]`` (eq. 2, physical moment),
    over the spheres ``i`` of agglomerate ``a``. ``Fi``, ``Ti``, ``arm = r_i - r_a``: (nsph, 3);
    ``F``, ``T``: (N, 3), overwritten.
    """
    for a in range(F.shape[0]):
        for k in range(3):
            F[a, k] = 0.0
            T[a, k] = 0.0
    for s in range(Fi.shape[0]):
        a = agg[s]
        for k in range(3):
            F[a, k] += Fi[s, k]
        T[a, 0] += Ti[s, 0] + arm[s, 1] * Fi[s, 2] - arm[s, 2] * Fi[s, 1]
        T[a, 1] += Ti[s, 1] + arm[s, 2] * Fi[s, 0] - arm[s, 0] * Fi[s, 2]
        T[a, 2] += Ti[s, 2] + arm[s, 0] * Fi[s, 1] - arm[s, 1] * Fi[s, 0]


# ---------------------------------------------------------------------------------------------
# orchestration
# ---------------------------------------------------------------------------------------------
def _f64(arr, shape):
    out = np.ascontiguousarray(np.asarray(arr, dtype=np.float64))
    return np.ascontiguousarray(np.broadcast_to(out, shape)).copy()


@dataclass
class Agglomerates:
    """State of ``N`` rigid agglomerates (structure of arrays, see the module docstring).

    Build with :meth:`create`. After any change of ``x``, ``v``, ``q`` or ``L`` call
    :meth:`update_spheres` before reading ``r``, ``arm``, ``vs`` (``advance`` does it).
    ``dvdt``, ``dwdt``: accelerations belonging to the loads of the last :meth:`advance` or
    :meth:`accelerations` call (for eqs 3-4, see ``solver.particles.contacts``).
    """

    a: float
    rho_s: float
    m0: float
    I0: float
    Lx: float
    kinds: list
    kind_id: np.ndarray  # (N,) int64 index into KINDS
    first: np.ndarray  # (N + 1,) int64
    x: np.ndarray
    v: np.ndarray
    q: np.ndarray
    L: np.ndarray
    m: np.ndarray
    Ib: np.ndarray
    body: np.ndarray
    agg: np.ndarray
    order: np.ndarray = field(default=None)  # (nsph,) int64 spheres sorted by body
    parent: np.ndarray = field(default=None)  # (N,) int64 initial agglomerate of each body
    omega: np.ndarray = field(default=None)
    dvdt: np.ndarray = field(default=None)
    dwdt: np.ndarray = field(default=None)
    r: np.ndarray = field(default=None)
    arm: np.ndarray = field(default=None)
    vs: np.ndarray = field(default=None)

    @classmethod
    def create(cls, kinds, x, q, a, rho_s, Lx=0.0, v=None, omega=None):
        """``kinds``: one kind name for all or a list of N; ``x`` (N, 3); ``q`` (N, 4) or (4,);
        ``v``, ``omega`` (world frame): (N, 3), (3,) or None (zero). ``Lx <= 0``: no wrapping."""
        x = np.array(x, dtype=np.float64, ndmin=2)
        N = x.shape[0]
        if isinstance(kinds, str):
            kinds = [kinds] * N
        kinds = list(kinds)
        if len(kinds) != N:
            raise ValueError("one kind per agglomerate is required")
        m0 = sphere_mass(a, rho_s)
        I0 = sphere_inertia(a, rho_s)
        body, agg, first, Ib, m = [], [], [0], np.empty((N, 3)), np.empty(N)
        for i, kd in enumerate(kinds):
            d, _ = shape(kd, a)
            body.append(d)
            agg += [i] * len(d)
            first.append(first[-1] + len(d))
            Ib[i] = np.diag(inertia_tensor(d, m0, I0))
            m[i] = len(d) * m0
        q = _f64(q, (N, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        v = np.zeros((N, 3)) if v is None else _f64(v, (N, 3))
        w = np.zeros((N, 3)) if omega is None else _f64(omega, (N, 3))
        R = quat_to_matrix(q)
        Iw = np.einsum("aij,aj,akj->aik", R, Ib, R)
        L = np.ascontiguousarray(np.einsum("aij,aj->ai", Iw, w))
        nsph = first[-1]
        self = cls(
            a=float(a), rho_s=float(rho_s), m0=m0, I0=I0, Lx=float(Lx) if Lx else 0.0,
            kinds=kinds, kind_id=np.array([KINDS.index(k) for k in kinds], dtype=np.int64),
            first=np.array(first, dtype=np.int64), x=x.copy(), v=v, q=q, L=L, m=m, Ib=Ib,
            body=np.ascontiguousarray(np.vstack(body)), agg=np.array(agg, dtype=np.int64),
            order=np.arange(nsph, dtype=np.int64), parent=np.arange(N, dtype=np.int64), omega=w.copy(), dvdt=np.zeros((N, 3)), dwdt=np.zeros((N, 3)),
            r=np.zeros((nsph, 3)), arm=np.zeros((nsph, 3)), vs=np.zeros((nsph, 3)),
        )
        if self.Lx > 0.0:
            self.x[:, 0] %= self.Lx
        self.update_spheres()
        return self

    @property
    def n(self):
        return self.x.shape[0]

    def update_spheres(self):
        """Refresh ``omega``, sphere positions ``r``, lever arms ``arm`` and velocities ``vs``."""
        sphere_kinematics(self.x, self.v, self.q, self.L, self.Ib, self.body, self.agg,
                          self.r, self.arm, self.vs, self.omega)

    def loads(self, Fi, Ti):
        """Total force and torque about the centre of mass (N, 3) from sphere loads (nsph, 3)."""
        F = np.empty((self.n, 3))
        T = np.empty((self.n, 3))
        assemble_loads(np.ascontiguousarray(Fi, dtype=np.float64),
                       np.ascontiguousarray(Ti, dtype=np.float64), self.arm, self.agg, F, T)
        return F, T

    def accelerations(self, F, T):
        """Set ``dvdt``, ``dwdt``, ``omega`` for total loads ``F``, ``T`` at the current state."""
        accelerations(self.q, self.L, self.m, self.Ib, np.ascontiguousarray(F, dtype=np.float64),
                      np.ascontiguousarray(T, dtype=np.float64), self.dvdt, self.dwdt, self.omega)

    def advance(self, F, T, dt):
        """One step of eq. 2 (see :func:`advance`), then :meth:`update_spheres`."""
        advance(self.x, self.v, self.q, self.L, self.m, self.Ib,
                np.ascontiguousarray(F, dtype=np.float64), np.ascontiguousarray(T, dtype=np.float64),
                float(dt), self.Lx, self.dvdt, self.dwdt, self.omega)
        self.update_spheres()

    def inertia_world(self):
        """World-frame inertia tensors ``R diag(Ib) R^T`` (N, 3, 3)."""
        R = quat_to_matrix(self.q)
        return np.einsum("aij,aj,akj->aik", R, self.Ib, R)

    def kinetic_energy(self):
        """Translational plus rotational kinetic energy per agglomerate (N,)."""
        R = quat_to_matrix(self.q)
        Lb = np.einsum("aji,aj->ai", R, self.L)
        return 0.5 * self.m * np.sum(self.v**2, 1) + 0.5 * np.sum(Lb**2 / self.Ib, 1)

    def spheres_of(self, kind):
        """Agglomerate indices (Nk,) of one kind and the sphere index array (Nk, n) of each (in
        body order; the bodies of a broken agglomerate are of kind ``FRAGMENT``, not of its kind)."""
        sel = np.flatnonzero(self.kind_id == KINDS.index(kind))
        return sel, self.order[self.first[sel][:, None] + np.arange(NSPHERES[kind])[None, :]]

    def spheres_of_body(self, a):
        """Global indices of the spheres of body ``a``, in body order."""
        return self.order[self.first[a]:self.first[a + 1]]

    def split(self, a, groups):
        """Break body ``a`` into one rigid body per group of its spheres (global indices; the
        groups partition its spheres). Each part gets its own mass, centre of mass and inertia
        tensor (eq. A1 of the seed for its spheres, in its principal frame) and the rigid motion
        it had as part of ``a``: ``v_f = v_a + w_a x (x_f - x_a)``, ``L_f = I_f w_a``. So the
        momentum ``sum m_f v_f = m_a v_a`` and the angular momentum about the old centre
        ``sum [L_f + (x_f - x_a) x m_f v_f] = L_a`` are conserved exactly (parallel-axis rule).
        Body ``a`` becomes the first part, the others are appended; all parts, and every body
        that has lost a bond, are of kind ``FRAGMENT``. Returns the body indices of the parts."""
        own = self.spheres_of_body(a)
        groups = [np.asarray(g, dtype=np.int64) for g in groups]
        if sorted(np.concatenate(groups).tolist()) != sorted(own.tolist()):
            raise ValueError(f"the groups {[g.tolist() for g in groups]} do not partition the spheres "
                             f"{own.tolist()} of body {a}")
        R = quat_to_matrix(self.q[a])
        w = self.omega[a].copy()
        xa, va = self.x[a].copy(), self.v[a].copy()
        new = dict(x=[], v=[], q=[], L=[], m=[], Ib=[])
        for g in groups:
            d = self.body[g]  # offsets of the parent's body frame
            c = d.mean(axis=0)
            off = d - c
            inertia = inertia_tensor(off, self.m0, self.I0)
            if np.allclose(inertia, inertia[0, 0] * np.eye(3), rtol=1e-12, atol=0.0):
                vec, mom = np.eye(3), np.diag(inertia).copy()  # isotropic (a sphere, a tetrahedron): keep the frame
            else:
                mom, vec = np.linalg.eigh(inertia)
                if np.linalg.det(vec) < 0.0:
                    vec[:, 2] = -vec[:, 2]
            self.body[g] = off @ vec
            Rf = R @ vec
            arm = R @ c
            xf = xa + arm
            if self.Lx > 0.0:
                xf[0] %= self.Lx
            new["x"].append(xf)
            new["v"].append(va + np.cross(w, arm))
            new["q"].append(matrix_to_quat(Rf))
            new["L"].append(Rf @ (mom * (Rf.T @ w)))
            new["m"].append(len(g) * self.m0)
            new["Ib"].append(mom)
        ids = [a] + list(range(self.n, self.n + len(groups) - 1))
        grow = len(groups) - 1
        for name in ("x", "v", "q", "L", "omega", "dvdt", "dwdt", "Ib"):
            arr = getattr(self, name)
            setattr(self, name, np.ascontiguousarray(np.concatenate([arr, np.zeros((grow,) + arr.shape[1:])])))
        self.m = np.concatenate([self.m, np.zeros(grow)])
        self.parent = np.concatenate([self.parent, np.full(grow, self.parent[a], dtype=np.int64)])
        self.kinds = list(self.kinds) + [FRAGMENT] * grow
        self.kinds[a] = FRAGMENT
        self.kind_id = np.concatenate([self.kind_id, np.zeros(grow, dtype=np.int64)])
        self.kind_id[ids] = -1
        for k, (b, g) in enumerate(zip(ids, groups)):
            for name in ("x", "v", "q", "L", "m", "Ib"):
                getattr(self, name)[b] = new[name][k]
            self.agg[g] = b
        self._reorder()
        self.update_spheres()
        return ids

    def parent_motion(self, n_parents):
        """Centre of mass, velocity, angular velocity and orientation of each agglomerate of the
        initial packing (``n_parents`` rows): those of its body while it is in one piece; for a
        broken one the mass-weighted centre (x unwrapped about its first part) and velocity of
        its parts, and NaN for the angular velocity and orientation (it has none)."""
        if self.n == n_parents:
            return self.x, self.v, self.omega, self.q
        x, v = self.x[:n_parents].copy(), self.v[:n_parents].copy()
        w, q = self.omega[:n_parents].copy(), self.q[:n_parents].copy()
        for p in np.unique(self.parent[n_parents:]):
            parts = np.flatnonzero(self.parent == p)
            m = self.m[parts][:, None]
            xs = self.x[parts].copy()
            if self.Lx > 0.0:
                xs[:, 0] -= self.Lx * np.round((xs[:, 0] - xs[0, 0]) / self.Lx)
            x[p] = (m * xs).sum(axis=0) / m.sum()
            if self.Lx > 0.0:
                x[p, 0] %= self.Lx
            v[p] = (m * self.v[parts]).sum(axis=0) / m.sum()
            w[p] = np.nan
            q[p] = np.nan
        return x, v, w, q

    def mark_fragment(self, a):
        """Body ``a`` keeps its spheres but has lost a bond: its contact split follows its bond graph."""
        self.kinds = list(self.kinds)
        self.kinds[a] = FRAGMENT
        self.kind_id[a] = -1

    def _reorder(self):
        """``order`` and ``first`` from ``agg`` (spheres sorted by body, stable)."""
        self.order = np.ascontiguousarray(np.argsort(self.agg, kind="stable"), dtype=np.int64)
        first = np.zeros(self.n + 1, dtype=np.int64)
        first[1:] = np.cumsum(np.bincount(self.agg, minlength=self.n))
        self.first = first

    #: per-body arrays and per-sphere structure of a checkpoint (``structure``)
    _STRUCTURE = ("agg", "body", "m", "Ib", "parent", "kind_id")

    def structure(self):
        """The body structure a split changes, for checkpoints (``restore_structure``)."""
        return {f"structure_{k}": np.array(getattr(self, k)) for k in self._STRUCTURE}

    def restore_structure(self, st):
        """Undo ``structure``: bodies as they were when it was taken (before restoring x, v, q, L)."""
        n = st["structure_m"].shape[0]
        for name in ("x", "v", "q", "L", "omega", "dvdt", "dwdt"):
            arr = getattr(self, name)
            setattr(self, name, np.zeros((n,) + arr.shape[1:]))
        for k in self._STRUCTURE:
            setattr(self, k, np.ascontiguousarray(st[f"structure_{k}"]))
        self.kinds = [FRAGMENT if k < 0 else KINDS[k] for k in self.kind_id.tolist()]
        self._reorder()
