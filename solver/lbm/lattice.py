"""The D3Q19 velocity set.

Directions are ordered so that each moving direction ``q`` (odd) is followed by its opposite
``q + 1``: ``opposite[q]`` is the direction with velocity ``-c[q]``.
"""
import numpy as np

Q = 19

#: lattice velocities c_q (x, y, z)
c = np.array(
    [
        (0, 0, 0),
        (1, 0, 0), (-1, 0, 0),
        (0, 1, 0), (0, -1, 0),
        (0, 0, 1), (0, 0, -1),
        (1, 1, 0), (-1, -1, 0),
        (1, -1, 0), (-1, 1, 0),
        (1, 0, 1), (-1, 0, -1),
        (1, 0, -1), (-1, 0, 1),
        (0, 1, 1), (0, -1, -1),
        (0, 1, -1), (0, -1, 1),
    ],
    dtype=np.int64,
)

#: lattice weights w_q
w = np.array([1.0 / 3.0] + [1.0 / 18.0] * 6 + [1.0 / 36.0] * 12)

#: index of the opposite direction
opposite = np.array([0] + [q + 1 if q % 2 == 1 else q - 1 for q in range(1, Q)], dtype=np.int64)

#: lattice speed of sound squared
cs2 = 1.0 / 3.0


def equilibrium(rho, u):
    """Second-order equilibrium f_q^eq = w_q rho (1 + 3 c.u + 4.5 (c.u)^2 - 1.5 u^2).

    ``rho`` has shape S, ``u`` shape (3, *S); returns shape (19, *S). A reference implementation
    for tests and initial states (the fused kernel has its own inlined copy).
    """
    rho = np.asarray(rho, dtype=float)
    u = np.asarray(u, dtype=float)
    cu = np.tensordot(c.astype(float), u, axes=(1, 0))
    usq = np.sum(u * u, axis=0)
    wq = w.reshape((Q,) + (1,) * rho.ndim)
    return wq * rho * (1.0 + 3.0 * cu + 4.5 * cu * cu - 1.5 * usq)
