"""Solid geometry on the padded lattice: walls, the contraction ridge, bounce-back links.

Arrays are padded by one ghost layer per side (see docs/architecture.md): padded index p sits at
coordinate p - 0.5. Walls are half-way between the last fluid node and the ghost node, so the
channel walls lie at y = 0, y = H, z = 0, z = H. Ghost layers along a periodic axis hold periodic
images and are filled by the fluid step; ghost layers along a walled axis are solid.
"""
from dataclasses import dataclass, field

import numpy as np

from . import lattice


class GeometryError(ValueError):
    """A geometry parameter outside its allowed range."""


@dataclass(frozen=True)
class Ridge:
    """A rectangular ridge spanning all of y: solid for x0 <= x < x1 and z < h (and z > H - h when
    symmetric), in continuous coordinates (node-aligned)."""

    h: int
    x0: int
    x1: int
    symmetric: bool = False


@dataclass
class Geometry:
    """Box of nx x ny x nz fluid-capable nodes with its solid mask and boundary links.

    ``wall_velocity`` maps a wall name ('z-', 'z+', 'y-', 'y+') to its velocity (moving walls,
    for the shear cell); unlisted walls are at rest.
    """

    nx: int
    ny: int
    nz: int
    periodic: tuple = (True, False, False)
    ridge: Ridge | None = None
    wall_velocity: dict = field(default_factory=dict)

    def __post_init__(self):
        for name, n in (("nx", self.nx), ("ny", self.ny), ("nz", self.nz)):
            if int(n) != n or n < 1:
                raise GeometryError(f"{name} = {n!r} is outside the allowed range: integer >= 1")
        if self.ridge is not None:
            r = self.ridge
            if not (0 <= r.x0 < r.x1 <= self.nx):
                raise GeometryError(f"ridge x-range [{r.x0}, {r.x1}) is outside the allowed range [0, {self.nx}]")
            if not (1 <= r.h < self.nz // (2 if r.symmetric else 1)):
                raise GeometryError(f"ridge height h = {r.h} is outside the allowed range [1, {self.nz // 2})")
        self.shape = (self.nz + 2, self.ny + 2, self.nx + 2)
        self.solid = self._solid_mask()
        self.fluid_count = int((~self.solid[1:-1, 1:-1, 1:-1]).sum())
        self.segments = self._segments()
        self.link_dst, self.link_q, self.link_src, self.link_corr = self._links()

    # -- construction -------------------------------------------------------------------------
    def _solid_mask(self):
        nz, ny, nx = self.shape
        solid = np.zeros(self.shape, dtype=bool)
        if not self.periodic[2]:
            solid[0] = solid[-1] = True
        if not self.periodic[1]:
            solid[:, 0] = solid[:, -1] = True
        if not self.periodic[0]:
            solid[:, :, 0] = solid[:, :, -1] = True
        if self.ridge is not None:
            r = self.ridge
            xs = slice(r.x0 + 1, r.x1 + 1)
            solid[1:r.h + 1, :, xs] = True
            if r.symmetric:
                solid[self.nz - r.h + 1:self.nz + 1, :, xs] = True
        # periodic images in the ghost layers (for link detection only)
        if self.periodic[0]:
            solid[:, :, 0] = solid[:, :, self.nx]
            solid[:, :, -1] = solid[:, :, 1]
        if self.periodic[1]:
            solid[:, 0] = solid[:, self.ny]
            solid[:, -1] = solid[:, 1]
        if self.periodic[2]:
            solid[0] = solid[self.nz]
            solid[-1] = solid[1]
        return solid

    def _segments(self):
        """Runs of fluid nodes along x: rows (z, y, x_start, x_stop) in padded indices."""
        segs = []
        inner = ~self.solid[:, :, 1:-1]
        for z in range(1, self.nz + 1):
            for y in range(1, self.ny + 1):
                row = inner[z, y]
                if not row.any():
                    continue
                d = np.diff(np.concatenate(([0], row.astype(np.int8), [0])))
                starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
                for a, b in zip(starts, stops):
                    segs.append((z, y, a + 1, b + 1))
        return np.array(segs, dtype=np.int64).reshape(-1, 4)

    def _wall_of(self, sz, sy, sx):
        nz, ny, nx = self.shape
        if sz == 0:
            return "z-"
        if sz == nz - 1:
            return "z+"
        if sy == 0:
            return "y-"
        if sy == ny - 1:
            return "y+"
        return None

    def _links(self):
        """Half-way bounce-back links: fluid node x, direction q pointing from the solid node
        s = x - c_q into the fluid. Flat padded indices. Across a periodic x boundary s is
        wrapped into the box (the fluid kernel streams across it directly); across periodic y or z
        it is left in the ghost layer, which the fluid step fills with periodic images."""
        nz, ny, nx = self.shape
        fz, fy, fx = np.nonzero(~self.solid)
        keep = (fz >= 1) & (fz <= self.nz) & (fy >= 1) & (fy <= self.ny) & (fx >= 1) & (fx <= self.nx)
        fz, fy, fx = fz[keep], fy[keep], fx[keep]
        dst, qs, src, corr = [], [], [], []
        for q in range(1, lattice.Q):
            cx, cy, cz = lattice.c[q]
            sz, sy, sx = fz - cz, fy - cy, fx - cx
            hit = self.solid[sz, sy, sx]
            if not hit.any():
                continue
            d = np.ravel_multi_index((fz[hit], fy[hit], fx[hit]), self.shape)
            sxw = (sx[hit] - 1) % self.nx + 1 if self.periodic[0] else sx[hit]
            s = np.ravel_multi_index((sz[hit], sy[hit], sxw), self.shape)
            k = np.zeros(d.size)
            if self.wall_velocity:
                for n, (a, b, e) in enumerate(zip(sz[hit], sy[hit], sx[hit])):
                    uw = self.wall_velocity.get(self._wall_of(a, b, e))
                    if uw is not None:
                        # moving wall (Ladd): f_q(x) = f*_{-q}(x) + 6 w_q rho_w c_q . u_w
                        k[n] = 6.0 * lattice.w[q] * float(np.dot(lattice.c[q], uw))
            dst.append(d)
            src.append(s)
            qs.append(np.full(d.size, q, dtype=np.int64))
            corr.append(k)
        if not dst:
            e = np.zeros(0, dtype=np.int64)
            return e, e, e, np.zeros(0)
        return (np.concatenate(dst), np.concatenate(qs), np.concatenate(src), np.concatenate(corr))

    # -- queries ------------------------------------------------------------------------------
    @property
    def fluid_mask(self):
        """Boolean mask of fluid nodes, shape (nz, ny, nx), unpadded."""
        return ~self.solid[1:-1, 1:-1, 1:-1]


def channel(units):
    """Geometry of the seed's channel from a ChannelUnits: periodic in x, four side walls, and the
    ridge on z = 0 (or on both z walls when symmetric), centred at x = L/2."""
    ridge = None
    if units.ridge_h > 0:
        x0 = (units.L - units.ridge_w) // 2
        ridge = Ridge(units.ridge_h, x0, x0 + units.ridge_w, units.contraction == "symmetric")
    return Geometry(units.L, units.H, units.H, (True, False, False), ridge)


def channel_fluid_count(units):
    """Fluid nodes of ``channel(units)`` without building its mask: H x H x L less the ridge
    (h x w nodes across all of y, twice when symmetric)."""
    ridge = units.ridge_h * units.ridge_w * units.H * (2 if units.contraction == "symmetric" else 1)
    return units.H * units.H * units.L - ridge
