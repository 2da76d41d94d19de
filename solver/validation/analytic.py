"""Closed-form reference solutions used for initial states and tests."""
import numpy as np


def duct_profile(H, f0, mu, nterms=41):
    """Laminar flow in a square duct of side H driven by a body force f0 (Fourier series), on the
    node centres (j + 0.5, k + 0.5): array (H, H) indexed [z, y]. Its mean is 0.035144 f0 H^2/mu
    and its peak 0.073671 f0 H^2/mu."""
    s = np.arange(H) + 0.5
    y, z = s[None, :], s[:, None]
    u = np.zeros((H, H))
    for n in range(1, 2 * nterms, 2):
        u += (1.0 - np.cosh(n * np.pi * (z - H / 2) / H) / np.cosh(n * np.pi / 2)) * np.sin(n * np.pi * y / H) / n ** 3
    return 4.0 * f0 * H ** 2 / (np.pi ** 3 * mu) * u


def duct_velocity_and_rotation(points, H, f0, mu, nterms=41):
    """The square-duct flow of ``duct_profile`` at continuous positions ``points`` (n, 3) (x, y,
    z; walls at 0 and H): streamwise velocity and the local rotation rate of the fluid, half
    its vorticity, omega = (0, du/dz / 2, -du/dy / 2), from the derivatives of the same series.
    Returns (velocity (n, 3), omega (n, 3))."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    y, z = p[:, 1:2], p[:, 2:3]
    n = np.arange(1, 2 * nterms, 2, dtype=np.float64)[None, :]
    k = n * np.pi / H
    zc = k * (z - H / 2)
    c = np.cosh(n * np.pi / 2)
    shape_z = 1.0 - np.cosh(zc) / c
    scale = 4.0 * f0 * H ** 2 / (np.pi ** 3 * mu)
    u = scale * np.sum(shape_z * np.sin(k * y) / n ** 3, axis=1)
    du_dy = scale * np.sum(shape_z * k * np.cos(k * y) / n ** 3, axis=1)
    du_dz = scale * np.sum(-k * np.sinh(zc) / c * np.sin(k * y) / n ** 3, axis=1)
    vel = np.zeros_like(p)
    vel[:, 0] = u
    omega = np.zeros_like(p)
    omega[:, 1] = 0.5 * du_dz
    omega[:, 2] = -0.5 * du_dy
    return vel, omega
