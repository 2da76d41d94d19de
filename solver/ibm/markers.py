"""Lagrangian markers of a sphere: count, placement, and the volume each stands for.

Each primary sphere (input radius ``a_input``) carries ``N_L`` markers on a shell of radius
``r_m = a_input - retraction``, placed with the golden-angle (Fibonacci) spiral, which gives each
point nearly the same share of the surface. The count follows Uhlmann's rule
``N_L = round(pi/3 (12 r_m^2 + 1))``, about one marker per lattice-cell area of the shell (409
markers at r_m = 5.7). Each marker stands for the volume
``dV = (4 pi / 3)((r_m + 1/2)^3 - (r_m - 1/2)^3) / N_L`` of a shell one lattice spacing thick,
which is 1 with Uhlmann's count (up to the rounding of ``N_L``). The markers keep their offsets
from the centre in the world frame (a sphere looks the same in every orientation); the spin enters
through the target velocity only. ``retraction`` (default 0.3, Breugem 2012) pulls the shell
inside the input surface, against the outward shift of the effective surface caused by the diffuse
kernel; the offset that remains is absorbed by the Ladd calibration (``solver/ibm/calibration.py``),
which maps a wanted hydrodynamic radius to ``a_input`` for given settings.
"""
import math

import numpy as np


def marker_count(r):
    """Uhlmann's marker count for a shell of radius ``r`` (lattice units): pi/3 (12 r^2 + 1)."""
    return max(1, int(round(math.pi / 3.0 * (12.0 * r * r + 1.0))))


def fibonacci_sphere(n):
    """``n`` unit vectors spread evenly over the sphere (golden-angle spiral), shape (n, 3)."""
    k = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * k / n
    rho = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    return np.ascontiguousarray(np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1))


def marker_volume(r, n):
    """Volume per marker: a shell one lattice spacing thick around radius ``r``, over ``n``."""
    lo = max(r - 0.5, 0.0)
    return 4.0 * np.pi / 3.0 * ((r + 0.5) ** 3 - lo ** 3) / n

