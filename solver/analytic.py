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
