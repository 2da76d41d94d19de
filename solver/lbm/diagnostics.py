"""Flow diagnostics computed from the populations: mass, bulk and peak velocity, Mach number,
deformation rate and the force on the walls.

Velocities follow Guo's forcing, u = (j + F/2)/rho from the pre-collision populations.
The deformation rate uses the non-equilibrium second moment (Chapman-Enskog, TRT even rate s+):
S_ab = -(Pi^neq_ab + (F_a u_b + u_a F_b)/2) / (2 rho cs^2 / s+), and gamma = (2 S_ab S_ab)^(1/2)
(seed, "Flow Field Impressions": gamma = (2 d_ij d_ij)^(1/2)).
"""
from dataclasses import dataclass
import math

import numpy as np

from . import lattice


@dataclass(frozen=True)
class Summary:
    """Global diagnostics of one fluid state (lattice units)."""

    mass: float
    u_bulk: float
    u_max: float
    mach_max: float
    where_max: tuple  # (x, y, z) fluid-node index of the peak speed


def summary(fluid, force=None):
    """Mass, bulk streamwise velocity (mean over the fluid volume), peak speed and Mach number.

    ``force``: total force at the fluid nodes (3, n_fluid) or None for the uniform body force
    (then in one pass over the populations, row by row, without field-sized temporaries:
    ``Fluid.plane_partials``).
    """
    if force is None:
        return _summary_uniform(fluid)
    nodes = fluid.fluid_nodes
    rho, u = fluid.velocity_at(nodes, force)
    speed2 = np.einsum("in,in->n", u, u)
    k = int(np.argmax(speed2))
    umax = math.sqrt(float(speed2[k])) if np.isfinite(speed2[k]) else float("nan")
    NZ, NY, NX = fluid.shape
    pz, rem = divmod(int(nodes[k]), NY * NX)
    py, px = divmod(rem, NX)
    return Summary(
        mass=float(rho.sum()),
        u_bulk=float(u[0].mean()),
        u_max=umax,
        mach_max=umax * math.sqrt(3.0),
        where_max=(px - 1, py - 1, pz - 1),
    )


def _summary_uniform(fluid):
    """:func:`summary` for the uniform body force, reduced plane by plane in z order."""
    NZ, NY, NX = fluid.shape
    geo = fluid.geometry
    part = fluid.plane_partials()[1:NZ - 1]
    bad = ~np.isfinite(part[:, 2])
    k = int(np.argmax(bad)) if bad.any() else int(np.argmax(part[:, 2]))
    umax = math.sqrt(part[k, 2]) if np.isfinite(part[k, 2]) else float("nan")
    pz, rem = divmod(int(part[k, 3]), NY * NX)
    py, px = divmod(rem, NX)
    mass, sux = part[:, 0].sum(), part[:, 1].sum()
    return Summary(mass=float(mass), u_bulk=float(sux) / geo.fluid_count, u_max=umax, mach_max=umax * math.sqrt(3.0),
                   where_max=(px - 1, py - 1, pz - 1))


def strain_rate(fluid, nodes, force=None):
    """Strain-rate tensor S (6, n) in the order xx, yy, zz, xy, xz, yz at flat padded ``nodes``."""
    rho, u = fluid.velocity_at(nodes, force)
    F = np.broadcast_to(fluid.body_force[:, None] if force is None else force, u.shape)
    M = fluid.second_moments_at(nodes)
    cs2 = lattice.cs2
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    S = np.empty_like(M)
    tau = 1.0 / fluid.rates.s_plus
    for m, (a, b) in enumerate(pairs):
        neq = M[m] - rho * u[a] * u[b]
        if a == b:
            neq = neq - (rho - 1.0) * cs2
        neq = neq + 0.5 * (F[a] * u[b] + u[a] * F[b])
        S[m] = -neq / (2.0 * rho * cs2 * tau)
    return S


def deformation_rate(fluid, nodes, force=None):
    """Generalised deformation rate gamma = (2 S_ab S_ab)^(1/2) at ``nodes`` (lattice units)."""
    S = strain_rate(fluid, nodes, force)
    return np.sqrt(2.0 * (S[0] ** 2 + S[1] ** 2 + S[2] ** 2 + 2.0 * (S[3] ** 2 + S[4] ** 2 + S[5] ** 2)))


def plane_nodes(fluid, y_index):
    """Flat padded indices of the plane y = y_index (all x, z; solid nodes included) and the
    mask of which are fluid, shaped (nz, nx)."""
    NZ, NY, NX = fluid.shape
    pz, px = np.meshgrid(np.arange(1, NZ - 1), np.arange(1, NX - 1), indexing="ij")
    nodes = (pz * NY + (y_index + 1)) * NX + px
    fluid_mask = ~fluid.geometry.solid[1:-1, y_index + 1, 1:-1]
    return nodes.astype(np.int64), fluid_mask


def plane_fields(fluid, y_index):
    """Velocity (3, nz, nx) and deformation rate (nz, nx) on the plane y = y_index; NaN in solids."""
    nodes, mask = plane_nodes(fluid, y_index)
    sel = nodes[mask]
    _, u = fluid.velocity_at(sel)
    g = deformation_rate(fluid, sel)
    U = np.full((3,) + mask.shape, np.nan)
    G = np.full(mask.shape, np.nan)
    U[:, mask] = u
    G[mask] = g
    return U, G


def wall_force(fluid):
    """Force of the fluid on all solid surfaces in the coming step (momentum exchange)."""
    return fluid.wall_momentum()
