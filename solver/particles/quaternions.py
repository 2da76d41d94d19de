"""Unit quaternions ``q = (w, x, y, z)`` of the agglomerate orientations: rotation matrices
(``R(q)`` maps body-frame vectors to the world frame), Hamilton product, exponential map, uniform
random orientations and the shortest arc onto an axis (numpy, vectorised over leading axes), and
the two scalar helpers of the rigid-body kernels (``rotmat``, ``qmul_right``)."""
import numpy as np

from .. import jit

#: body axis used to orient an agglomerate (see ``rigid``): body z
BODY_AXIS = np.array([0.0, 0.0, 1.0])


def quat_to_matrix(q):
    """Rotation matrix ``R(q)`` (body to world) of unit quaternions ``q`` (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[..., 0, 1] = 2.0 * (x * y - w * z)
    R[..., 0, 2] = 2.0 * (x * z + w * y)
    R[..., 1, 0] = 2.0 * (x * y + w * z)
    R[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[..., 1, 2] = 2.0 * (y * z - w * x)
    R[..., 2, 0] = 2.0 * (x * z - w * y)
    R[..., 2, 1] = 2.0 * (y * z + w * x)
    R[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


def matrix_to_quat(R):
    """Unit quaternion (4,) of a proper rotation matrix ``R`` (3, 3), ``quat_to_matrix(q) = R``
    (Shepperd's method: the largest of the four squared components is taken first)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    d = (t, R[0, 0], R[1, 1], R[2, 2])
    k = int(np.argmax(d))
    if k == 0:
        w = 0.5 * np.sqrt(1.0 + t)
        q = (w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w))
    elif k == 1:
        x = 0.5 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = ((R[2, 1] - R[1, 2]) / (4 * x), x, (R[0, 1] + R[1, 0]) / (4 * x), (R[0, 2] + R[2, 0]) / (4 * x))
    elif k == 2:
        y = 0.5 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        q = ((R[0, 2] - R[2, 0]) / (4 * y), (R[0, 1] + R[1, 0]) / (4 * y), y, (R[1, 2] + R[2, 1]) / (4 * y))
    else:
        z = 0.5 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        q = ((R[1, 0] - R[0, 1]) / (4 * z), (R[0, 2] + R[2, 0]) / (4 * z), (R[1, 2] + R[2, 1]) / (4 * z), z)
    q = np.array(q)
    return q / np.linalg.norm(q)


def quat_mul(p, q):
    """Hamilton product ``p q`` (..., 4); ``R(p q) = R(p) R(q)``."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([w, v], axis=-1)


def quat_exp(phi):
    """Unit quaternion of the rotation vector ``phi`` (..., 3): angle ``|phi|`` about ``phi``."""
    phi = np.asarray(phi, dtype=np.float64)
    ang = np.linalg.norm(phi, axis=-1, keepdims=True)
    half = 0.5 * ang
    # sin(|phi|/2)/|phi|, with its limit 1/2 at phi -> 0
    s = np.where(ang > 1e-8, np.sin(half) / np.where(ang > 1e-8, ang, 1.0), 0.5 - ang**2 / 48.0)
    return np.concatenate([np.cos(half), s * phi], axis=-1)


def quat_integrate(q, omega, dt, frame="world"):
    """Advance orientations by a constant angular velocity over ``dt`` (exact exponential map).

    ``frame="world"``: ``omega`` in the world frame, ``q <- exp(omega dt / 2) q``.
    ``frame="body"``: ``omega`` in the body frame, ``q <- q exp(omega dt / 2)``.
    The result is renormalised.
    """
    dq = quat_exp(np.asarray(omega, dtype=np.float64) * dt)
    out = quat_mul(dq, q) if frame == "world" else quat_mul(q, dq)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def random_orientation(rng, n=None):
    """Orientations uniformly distributed over SO(3) from a ``numpy.random.Generator``.

    A normalised 4-d Gaussian is uniform on the unit 3-sphere, i.e. Haar-uniform rotations.
    Returns ``(4,)`` when ``n`` is None, else ``(n, 4)``; ``w >= 0``.
    """
    g = rng.standard_normal(4 if n is None else (n, 4))
    g /= np.linalg.norm(g, axis=-1, keepdims=True)
    return np.where(g[..., :1] < 0.0, -g, g)


def quat_from_axis(world_vec, body_axis=BODY_AXIS):
    """Shortest-arc rotation that maps ``body_axis`` onto the direction of ``world_vec``.

    ``world_vec`` (..., 3), need not be normalised. The rotation about the axis itself is left as
    the identity (choose it separately, e.g. with a random spin about ``world_vec``, if needed).
    """
    u = np.asarray(body_axis, dtype=np.float64)
    u = u / np.linalg.norm(u)
    w = np.asarray(world_vec, dtype=np.float64)
    w = w / np.linalg.norm(w, axis=-1, keepdims=True)
    c = np.sum(u * w, axis=-1, keepdims=True)
    ax = np.cross(u, w)
    q = np.concatenate([1.0 + c, ax], axis=-1)
    # antiparallel: half turn about any axis perpendicular to u
    perp = np.cross(u, [1.0, 0.0, 0.0])
    if np.linalg.norm(perp) < 1e-6:
        perp = np.cross(u, [0.0, 1.0, 0.0])
    perp = perp / np.linalg.norm(perp)
    flip = (1.0 + c) < 1e-12
    q = np.where(flip, np.concatenate([np.zeros_like(c), np.broadcast_to(perp, ax.shape)], -1), q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@jit.kernel
def rotmat(q0, q1, q2, q3, R):
    """R(q) of one unit quaternion (q0, q1, q2, q3) into the (3, 3) array ``R`` (numba kernels)."""
    R[0, 0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    R[0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    R[0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    R[1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    R[1, 1] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    R[1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    R[2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    R[2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    R[2, 2] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)


@jit.kernel
def qmul_right(w0, w1, w2, w3, c, px, py, pz):
    """Hamilton product (w0, w1, w2, w3) (c, px, py, pz) as a tuple."""
    return (w0 * c - (w1 * px + w2 * py + w3 * pz),
            w0 * px + c * w1 + (w2 * pz - w3 * py),
            w0 * py + c * w2 + (w3 * px - w1 * pz),
            w0 * pz + c * w3 + (w1 * py - w2 * px))

