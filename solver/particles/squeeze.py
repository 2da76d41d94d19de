"""Exact radial resistance of two equal spheres approaching along their line of centres (physics
sheet section 4d): the Stimson-Jeffery / Maude / Brenner (1961) bispherical-coordinate series, in
the form of a sphere approaching a plane free surface (the mid-plane of the symmetric approach).

With F = 6 pi mu a U lambda (U: speed of each sphere, half the closing rate) and
cosh(alpha) = 1 + s/(2a) (s: gap between the surfaces)::

    lambda = (4/3) sinh(alpha) sum_{n>=1} n(n+1)/((2n-1)(2n+3))
             [ (4 cosh^2((n+1/2) alpha) + (2n+1)^2 sinh^2(alpha))
               / (2 sinh((2n+1) alpha) - (2n+1) sinh(2 alpha)) - 1 ],

lambda -> a/(2s) + (9/20) ln(a/s) + O(1) near contact, -> 1 far apart. Used by the calibrated
lubrication correction (:func:`calibrated_table`, from the shipped table of the resolved
resistance lambda_IBM) and the approach validation (``solver.validation.approach``).
"""
from functools import lru_cache
import math
from pathlib import Path

import numpy as np

#: largest (2n+1) alpha kept in the series: the bracket decays like exp(-(2n+1) alpha)
_ARG_MAX = 600.0


def lambda_exact(s_over_a):
    """lambda(s/a) of the series above, vectorised over ``s_over_a`` (> 0), float64."""
    sa = np.asarray(s_over_a, dtype=np.float64)
    if not np.all(sa > 0):
        raise ValueError("s_over_a must be > 0")
    flat = sa.ravel()
    out = np.empty_like(flat)
    alpha = np.arccosh(1.0 + 0.5 * flat)
    for k, al in enumerate(alpha):
        n = np.arange(1.0, max(2.0, 0.5 * _ARG_MAX / al))
        m = 2.0 * n + 1.0
        num = 4.0 * np.cosh(0.5 * m * al) ** 2 + m * m * np.sinh(al) ** 2
        den = 2.0 * np.sinh(m * al) - m * np.sinh(2.0 * al)
        out[k] = 4.0 / 3.0 * np.sinh(al) * np.sum(n * (n + 1.0) / ((2.0 * n - 1.0) * (2.0 * n + 3.0))
                                                   * (num / den - 1.0))
    return out.reshape(sa.shape)


# ---------------------------------------------------------------------------------------------
# the resolved resistance of the immersed boundaries, and the calibrated correction
# ---------------------------------------------------------------------------------------------
#: the shipped table of lambda_IBM (scripts/calibrate_lubrication.py)
TABLE_PATH = Path(__file__).with_name("data") / "lubrication_calibration.csv"
#: spacing in log s of the nodes of the correction handed to the kernels
NODE_DLOG = 0.02


def read_table(path=TABLE_PATH):
    """The calibration table: radii (nr,), s/a grid (ns,), lambda_IBM (nr, ns) (resolved
    interaction alone, the same grid for every radius)."""
    lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines or lines[0].split(",")[:3] != ["a", "s_over_a", "lambda_ibm"]:
        raise ValueError(f"{path}: expected the columns a,s_over_a,lambda_ibm,lambda_exact")
    rows = np.array([[float(v) for v in ln.split(",")[:3]] for ln in lines[1:]]).reshape(-1, 3)
    radii = np.unique(rows[:, 0])
    grid = np.unique(rows[:, 1])
    lam = np.full((radii.size, grid.size), np.nan)
    for a, sa, li in rows:
        lam[np.searchsorted(radii, a), np.searchsorted(grid, sa)] = li
    if not np.all(np.isfinite(lam)):
        raise ValueError(f"{path}: every radius must have a lambda_ibm at every s_over_a")
    return radii, grid, lam


def lambda_ibm(s_over_a, a, path=TABLE_PATH):
    """Resolved resistance lambda_IBM at radius ``a``: linear in log(s/a) on the table's grid and
    linear in a between its radii; constant (saturated) below the grid's smallest s/a. Raises
    ValueError naming ``interactions.prefactor`` outside the table's radii."""
    radii, grid, lam = read_table(path)
    if not radii[0] - 1e-9 <= a <= radii[-1] + 1e-9:
        raise ValueError(f"interactions.prefactor = 'calibrated' needs a sphere radius a in "
                         f"[{radii[0]:g}, {radii[-1]:g}] lattice units (the radii of {path.name}), got a = {a:g}")
    if radii.size == 1:
        row = lam[0]
    else:
        k = min(int(np.searchsorted(radii, a, side="right")) - 1, radii.size - 2)
        f = (a - radii[k]) / (radii[k + 1] - radii[k])
        row = (1.0 - f) * lam[k] + f * lam[k + 1]
    x = np.log(np.maximum(np.asarray(s_over_a, dtype=np.float64), grid[0]))
    return np.interp(x, np.log(grid), row)


@lru_cache(maxsize=16)
def calibrated_table(a, delta_over_a, path=TABLE_PATH):
    """Nodes of the calibrated correction for the lubrication kernels: (u0, du, dl, s0) with
    dl[k] = lambda_exact(s_k/a) - lambda_IBM(s_k/a) at s_k = exp(u0 + k du) (lattice units),
    s_0 = delta, s_last = s0 = the table's largest s/a times a, where dl is set to 0 (the taper:
    linear in log s over the last cell of the table's grid). Cached: do not modify dl."""
    radii, grid, _ = read_table(path)
    lam_top = grid[-1]
    u0 = math.log(delta_over_a * a)
    u1 = math.log(lam_top * a)
    n = max(2, int(math.ceil((u1 - u0) / NODE_DLOG)) + 1)
    du = (u1 - u0) / (n - 1)
    s_over_a = np.exp(u0 + du * np.arange(n)) / a
    dl = lambda_exact(s_over_a) - lambda_ibm(s_over_a, a, path)
    # taper: weight 1 up to the last-but-one grid point, linear in log s to 0 at the last one
    w = np.clip((math.log(lam_top) - np.log(s_over_a)) / (math.log(lam_top) - math.log(grid[-2])), 0.0, 1.0)
    dl = dl * w
    dl[-1] = 0.0
    return u0, du, dl, math.exp(u0 + du * (n - 1))
