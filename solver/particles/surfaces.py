"""Solid surfaces seen by the spheres and the gap of a sphere to each: plane walls of the channel or
box and the contraction ridge (one block on the z = 0 wall, or two facing blocks when symmetric).

``ContactGeometry`` describes them: x in [0, Lx), y in [0, Ly], z in [0, Lz]; each axis periodic
or bounded by two plane walls. The ridge spans all y, ``|x - xc| <= w/2`` (minimum image in x) and
``z <= h``, plus the mirror block ``z >= Lz - h`` when symmetric. The gap to a ridge is the
distance from the sphere centre to the nearest point of the block (face, edge or, with the side
walls, corner) minus ``a``; where the centre is over the ridge footprint the z wall below the ridge
is hidden and is not counted. Kernels receive the geometry packed in a float64 array
(``ContactGeometry.as_array``, layout ``GEOM_*``). Surface ids: ``SURF_X0 .. SURF_Z1`` for the six
planes, ``SURF_RIDGE_LO`` and ``SURF_RIDGE_HI`` for the ridge blocks. The gaps feed the sphere-wall
springs (eq. A4) and the sphere-wall lubrication (the wall form of eq. A3).
"""
from dataclasses import dataclass
import math

import numpy as np

from .. import jit
from .neighbours import minimum_image

# layout of the packed geometry array
GEOM_LX, GEOM_LY, GEOM_LZ, GEOM_PX, GEOM_PY, GEOM_PZ, GEOM_H, GEOM_W, GEOM_XC, GEOM_SYM = range(10)
GEOM_SIZE = 10

# surface ids
SURF_X0, SURF_X1, SURF_Y0, SURF_Y1, SURF_Z0, SURF_Z1, SURF_RIDGE_LO, SURF_RIDGE_HI = range(8)
N_SURF = 8
SURFACE_NAMES = ("x-", "x+", "y-", "y+", "z-", "z+", "ridge-lo", "ridge-hi")


@dataclass(frozen=True)
class ContactGeometry:
    """Solid surfaces seen by the spheres (see module docstring). ``ridge_xc=None``: Lx/2."""

    Lx: float
    Ly: float
    Lz: float
    periodic: tuple = (True, False, False)
    ridge_h: float = 0.0
    ridge_w: float = 0.0
    ridge_xc: float | None = None
    ridge_symmetric: bool = False

    def __post_init__(self):
        for name in ("Lx", "Ly", "Lz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is outside the allowed range (0, inf)")
        if len(self.periodic) != 3:
            raise ValueError("periodic needs one flag per axis (x, y, z)")
        if self.has_ridge:
            if self.periodic[2]:
                raise ValueError("a ridge sits on the z walls: z cannot be periodic")
            if not self.ridge_w < self.Lx:
                raise ValueError(f"ridge_w = {self.ridge_w!r} is outside the allowed range (0, Lx)")
            nr = 2 if self.ridge_symmetric else 1
            if not nr * self.ridge_h < self.Lz:
                raise ValueError(f"ridge_h = {self.ridge_h!r} is outside the allowed range (0, Lz/{nr})")

    @property
    def has_ridge(self):
        return self.ridge_h > 0 and self.ridge_w > 0

    @property
    def xc(self):
        return 0.5 * self.Lx if self.ridge_xc is None else float(self.ridge_xc)

    @classmethod
    def channel(cls, L, H, ridge_h=0.0, ridge_w=0.0, symmetric=False, xc=None):
        """The seed's channel: periodic x, walls at y = 0, H and z = 0, H, optional ridge."""
        return cls(float(L), float(H), float(H), (True, False, False), float(ridge_h), float(ridge_w),
                   xc, bool(symmetric))

    @classmethod
    def box(cls, Lx, Ly, Lz):
        """A closed box: walls on all six sides."""
        return cls(float(Lx), float(Ly), float(Lz), (False, False, False))

    @classmethod
    def from_lattice(cls, geo):
        """From a ``geometry.Geometry`` (nx, ny, nz, periodic, ridge with h, x0, x1, symmetric):
        the same walls and the same node-aligned ridge block. Moving walls are not modelled."""
        r = geo.ridge
        if r is None:
            return cls(float(geo.nx), float(geo.ny), float(geo.nz), tuple(bool(p) for p in geo.periodic))
        return cls(float(geo.nx), float(geo.ny), float(geo.nz), tuple(bool(p) for p in geo.periodic),
                   float(r.h), float(r.x1 - r.x0), 0.5 * (r.x0 + r.x1), bool(r.symmetric))

    def as_array(self):
        g = np.zeros(GEOM_SIZE)
        g[GEOM_LX], g[GEOM_LY], g[GEOM_LZ] = self.Lx, self.Ly, self.Lz
        g[GEOM_PX:GEOM_PZ + 1] = [1.0 if p else 0.0 for p in self.periodic]
        if self.has_ridge:
            g[GEOM_H], g[GEOM_W], g[GEOM_XC] = self.ridge_h, self.ridge_w, self.xc
            g[GEOM_SYM] = 1.0 if self.ridge_symmetric else 0.0
        return g



@jit.kernel
def separation(pos, i, j, geom):
    """Separation r_i - r_j of spheres i and j, minimum image on the periodic axes of ``geom``."""
    return (minimum_image(pos[i, 0] - pos[j, 0], geom[GEOM_LX], geom[GEOM_PX] != 0.0),
            minimum_image(pos[i, 1] - pos[j, 1], geom[GEOM_LY], geom[GEOM_PY] != 0.0),
            minimum_image(pos[i, 2] - pos[j, 2], geom[GEOM_LZ], geom[GEOM_PZ] != 0.0))


@jit.kernel
def _ridge_gap(dx, zr, a, hw, h):
    """Gap and (x, z) outward normal of a sphere to a ridge block spanning all y, occupying
    |dx| <= hw and zr <= h (zr: height above the wall carrying the block)."""
    qx = min(max(dx, -hw), hw)
    qz = min(zr, h)
    ex = dx - qx
    ez = zr - qz
    dist = math.sqrt(ex * ex + ez * ez)
    if dist > 0.0:
        return dist - a, ex / dist, ez / dist
    # centre inside the block: leave through the nearest face
    dside = hw - abs(dx)
    dtop = h - zr
    if dtop <= dside:
        return -dtop - a, 0.0, 1.0
    return -dside - a, (1.0 if dx >= 0.0 else -1.0), 0.0


@jit.kernel
def surface_gap(x, y, z, a, geom, surf):
    """Gap s (distance minus a) and outward unit normal of a sphere centred at (x, y, z) to one
    surface. Returns ``(exists, s, nx, ny, nz)``; ``exists`` is False when the surface is absent
    (periodic axis, no ridge) or hidden (the z wall under the ridge footprint)."""
    hw = 0.5 * geom[GEOM_W]
    h = geom[GEOM_H]
    ridge = h > 0.0 and hw > 0.0
    if surf == SURF_X0 or surf == SURF_X1 or surf == SURF_Y0 or surf == SURF_Y1 \
            or surf == SURF_Z0 or surf == SURF_Z1:
        ax = surf // 2
        if geom[GEOM_PX + ax] != 0.0:
            return False, 0.0, 0.0, 0.0, 0.0
        p = x if ax == 0 else (y if ax == 1 else z)
        L = geom[GEOM_LX + ax]
        if ax == 2 and ridge:
            dx = minimum_image(x - geom[GEOM_XC], geom[GEOM_LX], geom[GEOM_PX] != 0.0)
            if abs(dx) < hw and (surf == SURF_Z0 or geom[GEOM_SYM] != 0.0):
                return False, 0.0, 0.0, 0.0, 0.0
        if surf % 2 == 0:
            d, sg = p, 1.0
        else:
            d, sg = L - p, -1.0
        if ax == 0:
            return True, d - a, sg, 0.0, 0.0
        if ax == 1:
            return True, d - a, 0.0, sg, 0.0
        return True, d - a, 0.0, 0.0, sg
    if not ridge:
        return False, 0.0, 0.0, 0.0, 0.0
    dx = minimum_image(x - geom[GEOM_XC], geom[GEOM_LX], geom[GEOM_PX] != 0.0)
    if surf == SURF_RIDGE_LO:
        s, nx, nz = _ridge_gap(dx, z, a, hw, h)
        return True, s, nx, 0.0, nz
    if surf == SURF_RIDGE_HI and geom[GEOM_SYM] != 0.0:
        s, nx, nz = _ridge_gap(dx, geom[GEOM_LZ] - z, a, hw, h)
        return True, s, nx, 0.0, -nz
    return False, 0.0, 0.0, 0.0, 0.0


@jit.kernel
def wall_gaps(pos, a, geom, out):
    """Gap of every sphere to every surface, (nsph, N_SURF) into ``out``; +inf where absent."""
    for i in range(pos.shape[0]):
        for q in range(N_SURF):
            ok, s, _, _, _ = surface_gap(pos[i, 0], pos[i, 1], pos[i, 2], a, geom, q)
            out[i, q] = s if ok else np.inf
