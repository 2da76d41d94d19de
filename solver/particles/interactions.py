"""Short-range sphere interactions: radial lubrication (eqs A2/A3), soft-sphere repulsion (eq. A4),
wall distances and an O(N) neighbour search.

Laws (lattice units, one sphere radius ``a`` for all spheres)
------------------------------------------------------------
Gap and direction of a pair: ``s = |r1 - r2| - 2a``, ``n = (r1 - r2)/|r1 - r2|`` (minimum image in
periodic directions), relative centre velocity ``u12 = u1 - u2``.

* Radial lubrication, Nguyen & Ladd (2002) form of the seed's eq. A3 (A2 minus its value at the
  cut-off, so the correction vanishes continuously at ``s0``)::

      F_1 = -C mu a^2 (u12 . n) (1/s_e - 1/s0) n   for s < s0 = 0.2 a,   F_2 = -F_1,

  ``s_e = max(s, delta)`` with the saturation gap ``delta = 2e-4 a``. ``C = 3 pi / 2`` (the classical
  leading term for two equal spheres, option ``"classical"``, default) or ``C = 3 pi`` (the
  prefactor printed in the seed's eq. A2, option ``"seed"``); physics sheet section 4d.
  Sphere-wall lubrication (optional, off by default): same form with ``C = 6 pi`` and ``u12`` the
  sphere velocity (walls at rest), ``n`` the outward wall normal.
  Pairs of spheres of one agglomerate never interact (rigid bodies).
* Soft-sphere repulsion, eq. A4 of the seed: a linear spring along ``n``,
  ``F_1 = k (delta0 - s) n`` for ``s < delta0``; ``delta0 = 0.015 a`` for sphere-sphere and
  ``0.0075 a`` for sphere-wall contacts, one stiffness ``k = 0.75 (u_tau^2/delta0_ss^2) m0`` with
  ``m0 = rho_s (4 pi/3) a^3``, i.e. the spring work from ``s = delta0`` to ``s = 0`` is 0.75 times
  the kinetic energy ``m0 u_tau^2/2``. Radial, frictionless, elastic. Elastic energy of a contact:
  ``k (delta0 - s)^2 / 2``.

All forces are radial (through the sphere centres), so they exert no torque about a sphere centre;
the torque on an agglomerate is ``(r_i - r_a) x F_i``, formed downstream (``rigid.assemble_loads``).

Geometry
--------
``ContactGeometry`` describes the solid surfaces: x in [0, Lx), y in [0, Ly], z in [0, Lz]; each
axis periodic or bounded by two plane walls. Optional contraction ridge: a solid block spanning all
y, ``|x - xc| <= w/2`` (minimum image in x) and ``z <= h`` (on the z = 0 wall), plus the mirror block
``z >= Lz - h`` when symmetric. The gap to a ridge is the distance from the sphere centre to the
nearest point of the block (face, edge or, with the side walls, corner) minus ``a``; where the
centre is over the ridge footprint the z-wall below the ridge is hidden and is not counted.
Kernels receive the geometry packed in a float64 array (``ContactGeometry.as_array``, layout
``GEOM_*``). Surface ids: ``SURF_X0 .. SURF_Z1`` for the six planes, ``SURF_RIDGE_LO`` and
``SURF_RIDGE_HI`` for the ridge blocks.

Stiffness and time stepping (physics sheet sections 0.5 and 5)
-------------------------------------------------------------
In the seed's lattice units (a = 6, nu = 1.614, rho_s = 2.5, u_tau = 0.034965) ``k = 256``; a
sphere-sphere contact lasts ``pi sqrt(m0/(2k)) = 6.6`` steps, a sphere-wall one ``pi sqrt(m0/k) =
9.3`` steps, and explicit Euler lubrication at dt = 1 is unstable below gaps of ~0.11 lu (classical)
or ~0.2 lu (seed, and walls), far above the saturation gap 1.2e-3 lu, where the damping rate is
``C mu a^2 / delta / m_red ~ 200`` per step. What this module provides:

1. Cheap force kernels on a Verlet pair list, meant to be called at every particle sub-step
   (``InteractionParams.substeps`` gives the count for a target resolution of a contact). The
   soft-sphere spring is integrated explicitly by the caller (velocity Verlet, symplectic:
   elastic collisions stay elastic to O(dt^2)).
2. An implicit treatment of lubrication (``implicit_lubrication``): the force is linear in the
   relative normal velocity ``g = u12 . n``, ``F_1 = -zeta(s) g n`` with ``zeta = C mu a^2 Phi'(s)``.
   Per link (pair or sphere-wall) the impulse over a step is solved implicitly in g with ``W`` the
   inverse effective mass of the link along n, including the rotation of both agglomerates:
   ``W = 1/M_A + (d_1 x n).I_A^-1 (d_1 x n) + (same for B)``, ``d`` the lever arm of the sphere.

   * ``"frozen-gap"``: linearised backward Euler with the gap of the start of the step,
     ``J = -zeta(s) dt g_new``, i.e. ``g_new = g*/(1 + zeta dt W)``. Unconditionally stable, no sign
     reversal; the explicit rate is recovered when ``zeta dt W << 1``. But a sphere that moves by
     more than its gap in one step still sees the damping of the old, larger gap, and can run
     into contact (tested: a pair approaching at 20 u_tau, dt = 1, overlaps by 0.085 lu instead of
     stopping at 0.025 lu).
   * ``"gap-integral"`` (default): the same backward Euler with the damping averaged over the gap
     swept in the step, ``J = -C mu a^2 [Phi(s + g_new dt) - Phi(s)]`` (a discrete-gradient
     update; ``Phi`` is the primitive of 1/s_e - 1/s0, :func:`lubrication_potential`). The
     impulse of an approach then depends on the gaps only, as for the continuous law, so an
     isolated pair stops at the exact gap for any dt, and g keeps its sign. One scalar monotone
     equation per link, solved by safeguarded Newton. Call it just before the position update
     over the same dt.

   Links are processed one after the other on the updated velocities (Gauss-Seidel). Several
   links on one body are coupled; ``n_sweeps > 1`` iterates with accumulated impulses towards the
   coupled implicit solution (for ``"frozen-gap"``: ``(M + dt sum_l zeta_l n_l n_l^T) v = M v*``).
   The full effective mass (with rotation) is used rather than the translational reduced mass of
   the two agglomerates: with a too small ``W`` a stiff link would overshoot through the
   rotational compliance, which is what the implicit step is there to prevent.

Suggested use in the coupled step (hydrodynamic loads held fixed over one lattice step, split in
``n = params.substeps()`` particle sub-steps of ``h = 1/n``): per sub-step, kick the agglomerates by
``h/2`` with hydrodynamic + soft-sphere loads; apply ``implicit_lubrication(h, ...)``; drift by
``h``; refresh sphere positions and velocities; evaluate ``forces(..., explicit_lubrication=False)``;
kick by ``h/2``. With ``rigid.Agglomerates`` (which stores angular momentum), give the kernel copies
of ``v`` and ``omega`` and apply the returned sphere impulses instead, ``F = impulse`` through
``rigid.assemble_loads`` with ``v += F/m`` and ``L += T``: the same velocity change. The impulse
divided by h is the lubrication force on each sphere for the contact-force analysis (eq. 4).
Sphere-wall lubrication is off by default (the seed does not say it used it).

Neighbour search
----------------
``build_pair_list`` bins the spheres in a cell list (cells no smaller than the list radius
``r_list = 2a + cutoff gap + skin``; periodic axes wrap, walled axes do not) and keeps the pairs of
different agglomerates within ``r_list``; ``build_wall_list`` keeps the spheres within
``a + wall cutoff gap + skin`` of a surface. ``Interactions`` rebuilds both when a sphere has moved
more than half the skin since the last build (Verlet list), so that nothing in the cut-off is
missed. When the lists are empty a call costs only that displacement check: no force kernel runs.
"""
from dataclasses import dataclass
import math

import numpy as np
from .. import jit
from .neighbours import minimum_image

#: prefactor C of the sphere-sphere lubrication law (see module docstring)
PREFACTORS = {"classical": 1.5 * math.pi, "seed": 3.0 * math.pi}
#: prefactor of the sphere-wall lubrication law (leading term of Brenner's sphere-plane result)
WALL_PREFACTOR = 6.0 * math.pi

# layout of the packed geometry array
GEOM_LX, GEOM_LY, GEOM_LZ, GEOM_PX, GEOM_PY, GEOM_PZ, GEOM_H, GEOM_W, GEOM_XC, GEOM_SYM = range(10)
GEOM_SIZE = 10

# surface ids
SURF_X0, SURF_X1, SURF_Y0, SURF_Y1, SURF_Z0, SURF_Z1, SURF_RIDGE_LO, SURF_RIDGE_HI = range(8)
N_SURF = 8
SURFACE_NAMES = ("x-", "x+", "y-", "y+", "z-", "z+", "ridge-lo", "ridge-hi")
#: implicit lubrication schemes (see :func:`implicit_lubrication`)
IMPLICIT_SCHEMES = {"frozen-gap": 0, "gap-integral": 1}


# ---------------------------------------------------------------------------------------------
# parameters and geometry
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class InteractionParams:
    """Parameters of the lubrication and soft-sphere laws, from lattice quantities.

    ``a``: sphere radius, ``mu``: dynamic viscosity, ``u_tau``: wall-shear velocity, ``rho_s``:
    solid density (all lattice units, fluid density 1). Switches turn each interaction off;
    ``prefactor`` is ``"classical"`` (3 pi/2) or ``"seed"`` (3 pi). ``skin_over_a``: Verlet skin.
    """

    a: float
    mu: float
    u_tau: float
    rho_s: float
    prefactor: str = "classical"
    lubrication: bool = True
    lubrication_wall: bool = False
    soft_sphere: bool = True
    soft_sphere_wall: bool = True
    s0_over_a: float = 0.2
    delta_over_a: float = 2.0e-4
    delta0_ss_over_a: float = 0.015
    delta0_sw_over_a: float = 0.0075
    stiffness_factor: float = 0.75
    skin_over_a: float = 0.25

    def __post_init__(self):
        if self.prefactor not in PREFACTORS:
            raise ValueError(f"prefactor = {self.prefactor!r} is outside the allowed set {tuple(PREFACTORS)}")
        for name in ("a", "u_tau", "rho_s", "s0_over_a", "delta_over_a", "delta0_ss_over_a",
                     "delta0_sw_over_a", "stiffness_factor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is outside the allowed range (0, inf)")
        if not self.mu >= 0:
            raise ValueError(f"mu = {self.mu!r} is outside the allowed range [0, inf)")
        if not 0 < self.delta_over_a < self.s0_over_a:
            raise ValueError(f"delta_over_a = {self.delta_over_a!r} is outside the allowed range (0, s0_over_a)")
        if not self.skin_over_a >= 0:
            raise ValueError(f"skin_over_a = {self.skin_over_a!r} is outside the allowed range [0, inf)")

    @classmethod
    def from_units(cls, units, **switches):
        """From a ``units.ChannelUnits`` (a, mu, u_tau, density_ratio with fluid density 1)."""
        return cls(a=units.a, mu=units.mu, u_tau=units.u_tau, rho_s=units.density_ratio, **switches)

    # derived quantities (lattice units)
    @property
    def m0(self):
        """Mass of one sphere, rho_s (4 pi/3) a^3."""
        return self.rho_s * 4.0 / 3.0 * math.pi * self.a ** 3

    @property
    def s0(self):
        return self.s0_over_a * self.a

    @property
    def delta(self):
        """Saturation gap of the lubrication law."""
        return self.delta_over_a * self.a

    @property
    def c_lub(self):
        """C mu a^2 of the sphere-sphere lubrication law."""
        return PREFACTORS[self.prefactor] * self.mu * self.a ** 2

    @property
    def c_lub_wall(self):
        """6 pi mu a^2 of the sphere-wall lubrication law."""
        return WALL_PREFACTOR * self.mu * self.a ** 2

    @property
    def delta0_ss(self):
        return self.delta0_ss_over_a * self.a

    @property
    def delta0_sw(self):
        return self.delta0_sw_over_a * self.a

    @property
    def k(self):
        """Spring constant of eq. A4, the same for sphere-sphere and sphere-wall contacts."""
        return self.stiffness_factor * self.u_tau ** 2 / self.delta0_ss ** 2 * self.m0

    @property
    def skin(self):
        return self.skin_over_a * self.a

    @property
    def pair_gap_cutoff(self):
        """Largest gap at which any enabled sphere-sphere law acts (0 if none is enabled)."""
        return max(self.delta0_ss if self.soft_sphere else 0.0, self.s0 if self.lubrication else 0.0)

    @property
    def wall_gap_cutoff(self):
        """Largest gap at which any enabled sphere-wall law acts (0 if none is enabled)."""
        return max(self.delta0_sw if self.soft_sphere_wall else 0.0, self.s0 if self.lubrication_wall else 0.0)

    @property
    def pair_enabled(self):
        return self.soft_sphere or self.lubrication

    @property
    def wall_enabled(self):
        return self.soft_sphere_wall or self.lubrication_wall

    @property
    def contact_half_period_ss(self):
        """Duration pi sqrt(m_red/k) of a sphere-sphere spring contact, m_red = m0/2."""
        return math.pi * math.sqrt(0.5 * self.m0 / self.k)

    @property
    def contact_half_period_sw(self):
        """Duration pi sqrt(m0/k) of a sphere-wall spring contact."""
        return math.pi * math.sqrt(self.m0 / self.k)

    def substeps(self, dt=1.0, per_contact=20):
        """Sub-steps per outer step ``dt`` that resolve the shortest spring contact (of single
        spheres) with ``per_contact`` steps."""
        t = min(self.contact_half_period_ss, self.contact_half_period_sw)
        return max(1, int(math.ceil(per_contact * dt / t)))

    def explicit_lubrication_critical_gap(self, dt=1.0, wall=False):
        """Gap below which explicit Euler on the relative normal velocity of two single spheres (or
        a sphere and a wall) is unstable at time step dt: zeta(s) dt W = 2."""
        c = self.c_lub_wall if wall else self.c_lub
        W = (1.0 if wall else 2.0) / self.m0
        # c (1/s - 1/s0) = 2 / (dt W)
        return 1.0 / (2.0 / (dt * W * c) + 1.0 / self.s0)

    def as_dict(self):
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d.update(m0=self.m0, k=self.k, c_lub=self.c_lub, c_lub_wall=self.c_lub_wall, s0=self.s0,
                 delta=self.delta, delta0_ss=self.delta0_ss, delta0_sw=self.delta0_sw)
        return d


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


@dataclass
class ContactStats:
    """Counters of one force evaluation: engaged springs, largest overlap max(0, -s)/a, links inside
    the lubrication cut-off, elastic energy of the springs; sphere-sphere (ss) and sphere-wall (sw)."""

    n_contacts_ss: int = 0
    max_overlap_ss: float = 0.0
    n_lub_ss: int = 0
    energy_ss: float = 0.0
    n_contacts_sw: int = 0
    max_overlap_sw: float = 0.0
    n_lub_sw: int = 0
    energy_sw: float = 0.0

    @property
    def n_contacts(self):
        return self.n_contacts_ss + self.n_contacts_sw

    @property
    def max_overlap(self):
        return max(self.max_overlap_ss, self.max_overlap_sw)

    @property
    def elastic_energy(self):
        return self.energy_ss + self.energy_sw


# ---------------------------------------------------------------------------------------------
# numba kernels: geometry
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# numba kernels: neighbour search
# ---------------------------------------------------------------------------------------------
@jit.kernel
def _neighbour_cells(c, nc, periodic, out):
    """Distinct cell indices c-1, c, c+1 along one axis (wrapped or clipped); their count."""
    m = 0
    for off in (-1, 0, 1):
        cc = c + off
        if periodic:
            cc = cc % nc
        elif cc < 0 or cc >= nc:
            continue
        dup = False
        for q in range(m):
            if out[q] == cc:
                dup = True
        if not dup:
            out[m] = cc
            m += 1
    return m


@jit.kernel
def _scan_pairs(pos, agg, geom, r_list, nc, head, nxt, cell, pairs, fill):
    """Walk the cell list; count (and with ``fill`` store) pairs i < j of different agglomerates
    closer than r_list."""
    r2max = r_list * r_list
    cx = np.empty(3, np.int64)
    cy = np.empty(3, np.int64)
    cz = np.empty(3, np.int64)
    count = 0
    for i in range(pos.shape[0]):
        mx = _neighbour_cells(cell[i, 0], nc[0], geom[GEOM_PX] != 0.0, cx)
        my = _neighbour_cells(cell[i, 1], nc[1], geom[GEOM_PY] != 0.0, cy)
        mz = _neighbour_cells(cell[i, 2], nc[2], geom[GEOM_PZ] != 0.0, cz)
        for kz in range(mz):
            for ky in range(my):
                for kx in range(mx):
                    j = head[(cz[kz] * nc[1] + cy[ky]) * nc[0] + cx[kx]]
                    while j >= 0:
                        if j > i and agg[j] != agg[i]:
                            r2 = 0.0
                            for d in range(3):
                                dd = minimum_image(pos[i, d] - pos[j, d], geom[GEOM_LX + d], geom[GEOM_PX + d] != 0.0)
                                r2 += dd * dd
                            if r2 <= r2max:
                                if fill:
                                    pairs[count, 0] = i
                                    pairs[count, 1] = j
                                count += 1
                        j = nxt[j]
    return count


@jit.kernel
def build_pair_list(pos, agg, geom, r_list):
    """Pairs (i, j), i < j, of spheres of different agglomerates with centre distance <= r_list
    (minimum image on periodic axes), from a cell list with cells of size >= r_list. O(N).
    Returns an (npairs, 2) int64 array."""
    n = pos.shape[0]
    nc = np.empty(3, np.int64)
    for d in range(3):
        nc[d] = max(1, int(geom[GEOM_LX + d] // r_list))
    head = -np.ones(nc[0] * nc[1] * nc[2], np.int64)
    nxt = np.empty(n, np.int64)
    cell = np.empty((n, 3), np.int64)
    for i in range(n):
        for d in range(3):
            L = geom[GEOM_LX + d]
            p = pos[i, d]
            if geom[GEOM_PX + d] != 0.0:
                p -= L * np.floor(p / L)
            c = int(p * nc[d] / L)
            cell[i, d] = min(max(c, 0), nc[d] - 1)
        ci = (cell[i, 2] * nc[1] + cell[i, 1]) * nc[0] + cell[i, 0]
        nxt[i] = head[ci]
        head[ci] = i
    dummy = np.empty((0, 2), np.int64)
    count = _scan_pairs(pos, agg, geom, r_list, nc, head, nxt, cell, dummy, False)
    pairs = np.empty((count, 2), np.int64)
    _scan_pairs(pos, agg, geom, r_list, nc, head, nxt, cell, pairs, True)
    return pairs


@jit.kernel
def build_wall_list(pos, a, geom, gap_list):
    """Indices (int64) of the spheres whose gap to some surface is <= gap_list."""
    n = pos.shape[0]
    keep = np.zeros(n, np.bool_)
    count = 0
    for i in range(n):
        for q in range(N_SURF):
            ok, s, _, _, _ = surface_gap(pos[i, 0], pos[i, 1], pos[i, 2], a, geom, q)
            if ok and s <= gap_list:
                keep[i] = True
        if keep[i]:
            count += 1
    out = np.empty(count, np.int64)
    m = 0
    for i in range(n):
        if keep[i]:
            out[m] = i
            m += 1
    return out


@jit.kernel
def max_displacement2(pos, pos_ref, geom):
    """Largest squared displacement (minimum image) of any sphere since pos_ref."""
    best = 0.0
    for i in range(pos.shape[0]):
        r2 = 0.0
        for d in range(3):
            dd = minimum_image(pos[i, d] - pos_ref[i, d], geom[GEOM_LX + d], geom[GEOM_PX + d] != 0.0)
            r2 += dd * dd
        if r2 > best:
            best = r2
    return best


# ---------------------------------------------------------------------------------------------
# numba kernels: forces
# ---------------------------------------------------------------------------------------------
@jit.kernel
def pair_forces(pos, vel, pairs, geom, a, soft_on, k, delta0, lub_on, c_lub, s0, delta_sat,
                f_soft, f_lub, contact_i, contact_j, contact_s):
    """Sphere-sphere soft-sphere (eq. A4) and explicit lubrication (eq. A3) forces over a pair list,
    added into ``f_soft`` and ``f_lub`` (nsph, 3). Engaged springs are listed in ``contact_i``,
    ``contact_j``, ``contact_s`` (gap). Returns ``(n_contacts, max_overlap_over_a, n_lub, energy)``."""
    cut = 0.0
    if soft_on:
        cut = max(cut, delta0)
    if lub_on:
        cut = max(cut, s0)
    rcut2 = (2.0 * a + cut) ** 2
    inv_s0 = 1.0 / s0
    ncon = 0
    nlub = 0
    maxov = 0.0
    energy = 0.0
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        dx = minimum_image(pos[i, 0] - pos[j, 0], geom[GEOM_LX], geom[GEOM_PX] != 0.0)
        dy = minimum_image(pos[i, 1] - pos[j, 1], geom[GEOM_LY], geom[GEOM_PY] != 0.0)
        dz = minimum_image(pos[i, 2] - pos[j, 2], geom[GEOM_LZ], geom[GEOM_PZ] != 0.0)
        r2 = dx * dx + dy * dy + dz * dz
        if r2 >= rcut2:
            continue
        r = math.sqrt(r2)
        nx, ny, nz = dx / r, dy / r, dz / r
        s = r - 2.0 * a
        fn = 0.0
        if soft_on and s < delta0:
            fn = k * (delta0 - s)
            f_soft[i, 0] += fn * nx
            f_soft[i, 1] += fn * ny
            f_soft[i, 2] += fn * nz
            f_soft[j, 0] -= fn * nx
            f_soft[j, 1] -= fn * ny
            f_soft[j, 2] -= fn * nz
            contact_i[ncon] = i
            contact_j[ncon] = j
            contact_s[ncon] = s
            ncon += 1
            energy += 0.5 * k * (delta0 - s) ** 2
            if -s / a > maxov:
                maxov = -s / a
        if lub_on and s < s0:
            se = max(s, delta_sat)
            g = (vel[i, 0] - vel[j, 0]) * nx + (vel[i, 1] - vel[j, 1]) * ny + (vel[i, 2] - vel[j, 2]) * nz
            fl = -c_lub * (1.0 / se - inv_s0) * g
            f_lub[i, 0] += fl * nx
            f_lub[i, 1] += fl * ny
            f_lub[i, 2] += fl * nz
            f_lub[j, 0] -= fl * nx
            f_lub[j, 1] -= fl * ny
            f_lub[j, 2] -= fl * nz
            nlub += 1
    return ncon, maxov, nlub, energy


@jit.kernel
def wall_forces(pos, vel, wall_list, geom, a, soft_on, k, delta0, lub_on, c_lub, s0, delta_sat,
                f_soft, f_lub, contact_i, contact_q, contact_s):
    """Sphere-wall soft-sphere (eq. A4 with the wall normal) and explicit lubrication forces for the
    spheres of ``wall_list``, added into ``f_soft``, ``f_lub``. Engaged springs are listed in
    ``contact_i`` (sphere), ``contact_q`` (surface id), ``contact_s``. Returns
    ``(n_contacts, max_overlap_over_a, n_lub, energy)``."""
    inv_s0 = 1.0 / s0
    ncon = 0
    nlub = 0
    maxov = 0.0
    energy = 0.0
    for m in range(wall_list.shape[0]):
        i = wall_list[m]
        for q in range(N_SURF):
            ok, s, nx, ny, nz = surface_gap(pos[i, 0], pos[i, 1], pos[i, 2], a, geom, q)
            if not ok:
                continue
            if soft_on and s < delta0:
                fn = k * (delta0 - s)
                f_soft[i, 0] += fn * nx
                f_soft[i, 1] += fn * ny
                f_soft[i, 2] += fn * nz
                contact_i[ncon] = i
                contact_q[ncon] = q
                contact_s[ncon] = s
                ncon += 1
                energy += 0.5 * k * (delta0 - s) ** 2
                if -s / a > maxov:
                    maxov = -s / a
            if lub_on and s < s0:
                se = max(s, delta_sat)
                g = vel[i, 0] * nx + vel[i, 1] * ny + vel[i, 2] * nz
                fl = -c_lub * (1.0 / se - inv_s0) * g
                f_lub[i, 0] += fl * nx
                f_lub[i, 1] += fl * ny
                f_lub[i, 2] += fl * nz
                nlub += 1
    return ncon, maxov, nlub, energy


@jit.kernel
def sphere_velocities(agg, arm, v_agg, w_agg, out):
    """Centre velocity of every sphere, v_a + w_a x (r_i - r_a), into ``out`` (nsph, 3)."""
    for i in range(agg.shape[0]):
        b = agg[i]
        out[i, 0] = v_agg[b, 0] + w_agg[b, 1] * arm[i, 2] - w_agg[b, 2] * arm[i, 1]
        out[i, 1] = v_agg[b, 1] + w_agg[b, 2] * arm[i, 0] - w_agg[b, 0] * arm[i, 2]
        out[i, 2] = v_agg[b, 2] + w_agg[b, 0] * arm[i, 1] - w_agg[b, 1] * arm[i, 0]


@jit.kernel
def _point_velocity_n(b, d, n, v_agg, w_agg):
    """(v_b + w_b x d) . n"""
    return ((v_agg[b, 0] + w_agg[b, 1] * d[2] - w_agg[b, 2] * d[1]) * n[0]
            + (v_agg[b, 1] + w_agg[b, 2] * d[0] - w_agg[b, 0] * d[2]) * n[1]
            + (v_agg[b, 2] + w_agg[b, 0] * d[1] - w_agg[b, 1] * d[0]) * n[2])


@jit.kernel
def _compliance(b, d, n, inv_mass, inv_inertia, c_out):
    """Inverse effective mass of body b along n at lever arm d: 1/M + (d x n).I^-1 (d x n);
    also writes I^-1 (d x n) (angular velocity change per unit impulse) into c_out."""
    cx = d[1] * n[2] - d[2] * n[1]
    cy = d[2] * n[0] - d[0] * n[2]
    cz = d[0] * n[1] - d[1] * n[0]
    for r in range(3):
        c_out[r] = inv_inertia[b, r, 0] * cx + inv_inertia[b, r, 1] * cy + inv_inertia[b, r, 2] * cz
    return inv_mass[b] + cx * c_out[0] + cy * c_out[1] + cz * c_out[2]


@jit.kernel
def lubrication_potential(s, s0, delta):
    """Phi(s) with dPhi/ds = 1/s_e - 1/s0 below s0 and 0 above (s_e = max(s, delta)): the damping
    of eq. A3 is zeta(s) = C mu a^2 Phi'(s), so the lubrication impulse of an approach from s1 to s2
    is -C mu a^2 (Phi(s2) - Phi(s1)), whatever the velocity history. Continuous and non-decreasing."""
    if s >= s0:
        return math.log(s0) - 1.0
    if s >= delta:
        return math.log(s) - s / s0
    return math.log(delta) - delta / s0 + (1.0 / delta - 1.0 / s0) * (s - delta)


@jit.kernel
def _lubrication_slope(s, s0, delta):
    """Phi'(s) = 1/s_e - 1/s0 below s0, 0 above."""
    if s >= s0:
        return 0.0
    return 1.0 / max(s, delta) - 1.0 / s0


@jit.kernel
def lubrication_increment(s, ds, s0, delta):
    """Phi(s + ds) - Phi(s) (see :func:`lubrication_potential`), integrated piecewise from the
    step ds itself, so that it stays accurate for |ds| << s (no cancellation)."""
    if ds == 0.0:
        return 0.0
    length = abs(ds)
    lo = s if ds > 0.0 else s + ds
    hi = lo + length
    tot = 0.0
    if lo < delta:                        # saturated part, u < delta
        tot += (1.0 / delta - 1.0 / s0) * (length if hi <= delta else delta - lo)
    b0 = max(lo, delta)
    b1 = min(hi, s0)
    if b1 > b0:                           # delta <= u < s0
        l2 = length if (lo >= delta and hi <= s0) else b1 - b0
        tot += math.log1p(l2 / b0) - l2 / s0
    return tot if ds > 0.0 else -tot


@jit.kernel
def _solve_gap_integral(b, s, dt, wc, s0, delta):
    """Root x of x + wc (Phi(s + x dt) - Phi(s)) = b (increasing in x, root between 0 and b):
    safeguarded Newton iteration, the iterate kept inside the bracket, so sign(x) = sign(b)."""
    if b == 0.0:
        return 0.0
    lo = min(b, 0.0)
    hi = max(b, 0.0)
    x = b / (1.0 + wc * dt * _lubrication_slope(s, s0, delta))
    for _ in range(100):
        F = x + wc * lubrication_increment(s, x * dt, s0, delta) - b
        if F == 0.0:
            return x
        if F > 0.0:
            hi = x
        else:
            lo = x
        xn = x - F / (1.0 + wc * dt * _lubrication_slope(s + x * dt, s0, delta))
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= 1e-15 * abs(b) or hi - lo <= 1e-15 * abs(b):
            return xn
        x = xn
    return x


@jit.kernel
def implicit_lubrication(dt, pos, agg, arm, pairs, wall_list, geom, a, pair_on, c_lub, wall_on,
                         c_lub_wall, s0, delta_sat, v_agg, w_agg, inv_mass, inv_inertia, n_sweeps,
                         scheme, impulse):
    """Implicit lubrication (eq. A3, and its sphere-wall form) over one step dt.

    For each link (pair, or sphere and surface) with relative normal velocity g (u1 - u2 along n,
    n from sphere 2 or the wall to sphere 1) and inverse effective mass W along n (translation and
    rotation of both bodies), the impulse J on sphere 1 (-J on sphere 2) solves

    * ``scheme = 0`` (frozen gap, linearised backward Euler): J = -zeta(s) dt g_new, so
      g_new = g*/(1 + zeta dt W);
    * ``scheme = 1`` (gap integral): J = -C mu a^2 (Phi(s + g_new dt) - Phi(s)), i.e. backward Euler
      with the damping averaged over the gap swept in the step (see :func:`lubrication_potential`);
      exact for an isolated pair whose gap moves by g_new dt, for any dt.

    with g_new = g* + W J. Both keep the sign of g (no reversal, no overshoot). Links are visited
    in order on the updated velocities (Gauss-Seidel); further sweeps correct the accumulated
    impulses towards the coupled solution. Links: gaps below s0 at the start of the step, and for
    scheme 1 also those that the current velocity would bring below s0 within dt.
    ``v_agg``, ``w_agg`` (nagg, 3) are updated in place; the impulse on each sphere is added into
    ``impulse`` (nsph, 3) (force = impulse/dt). ``arm`` (nsph, 3): r_i - r_a; ``inv_inertia``
    (nagg, 3, 3): world frame. Call it right before the position update over the same dt.
    Returns the number of links."""
    npair = pairs.shape[0] if pair_on else 0
    nwall = wall_list.shape[0] if wall_on else 0
    nmax = npair + nwall * N_SURF
    if nmax == 0:
        return 0
    li = np.empty(nmax, np.int64)       # sphere 1
    lj = np.empty(nmax, np.int64)       # sphere 2, -1 for a wall
    ln = np.empty((nmax, 3))
    ls = np.empty(nmax)                 # gap at the start of the step
    n = np.empty(3)
    di = np.empty(3)
    dj = np.empty(3)
    ci = np.empty(3)
    cj = np.empty(3)
    nl = 0
    for p in range(npair):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if agg[i] == agg[j]:
            continue
        dx = minimum_image(pos[i, 0] - pos[j, 0], geom[GEOM_LX], geom[GEOM_PX] != 0.0)
        dy = minimum_image(pos[i, 1] - pos[j, 1], geom[GEOM_LY], geom[GEOM_PY] != 0.0)
        dz = minimum_image(pos[i, 2] - pos[j, 2], geom[GEOM_LZ], geom[GEOM_PZ] != 0.0)
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        s = dist - 2.0 * a
        n[0], n[1], n[2] = dx / dist, dy / dist, dz / dist
        if s >= s0:
            if scheme == 0:
                continue
            for q in range(3):
                di[q] = arm[i, q]
                dj[q] = arm[j, q]
            g = _point_velocity_n(agg[i], di, n, v_agg, w_agg) - _point_velocity_n(agg[j], dj, n, v_agg, w_agg)
            if s + g * dt >= s0:
                continue
        li[nl] = i
        lj[nl] = j
        ln[nl, 0], ln[nl, 1], ln[nl, 2] = n[0], n[1], n[2]
        ls[nl] = s
        nl += 1
    for m in range(nwall):
        i = wall_list[m]
        for q in range(N_SURF):
            ok, s, nx, ny, nz = surface_gap(pos[i, 0], pos[i, 1], pos[i, 2], a, geom, q)
            if not ok:
                continue
            if s >= s0:
                if scheme == 0:
                    continue
                n[0], n[1], n[2] = nx, ny, nz
                for r in range(3):
                    di[r] = arm[i, r]
                if s + _point_velocity_n(agg[i], di, n, v_agg, w_agg) * dt >= s0:
                    continue
            li[nl] = i
            lj[nl] = -1
            ln[nl, 0], ln[nl, 1], ln[nl, 2] = nx, ny, nz
            ls[nl] = s
            nl += 1
    if nl == 0:
        return 0
    acc = np.zeros(nl)
    for sweep in range(n_sweeps):
        for l in range(nl):
            i = li[l]
            j = lj[l]
            A = agg[i]
            for r in range(3):
                n[r] = ln[l, r]
                di[r] = arm[i, r]
            W = _compliance(A, di, n, inv_mass, inv_inertia, ci)
            g = _point_velocity_n(A, di, n, v_agg, w_agg)
            B = -1
            c = c_lub_wall
            if j >= 0:
                B = agg[j]
                c = c_lub
                for r in range(3):
                    dj[r] = arm[j, r]
                W += _compliance(B, dj, n, inv_mass, inv_inertia, cj)
                g -= _point_velocity_n(B, dj, n, v_agg, w_agg)
            s = ls[l]
            # new relative velocity x from  x = g + W (J(x) - acc)
            b = g - W * acc[l]
            if scheme == 0:
                zdt = c * _lubrication_slope(s, s0, delta_sat) * dt
                x = b / (1.0 + zdt * W)
                J = -zdt * x
            else:
                x = _solve_gap_integral(b, s, dt, W * c, s0, delta_sat)
                J = -c * lubrication_increment(s, x * dt, s0, delta_sat)
            dJ = J - acc[l]
            acc[l] = J
            for r in range(3):
                v_agg[A, r] += dJ * n[r] * inv_mass[A]
                w_agg[A, r] += dJ * ci[r]
                impulse[i, r] += dJ * n[r]
            if B >= 0:
                for r in range(3):
                    v_agg[B, r] -= dJ * n[r] * inv_mass[B]
                    w_agg[B, r] -= dJ * cj[r]
                    impulse[j, r] -= dJ * n[r]
    return nl


# ---------------------------------------------------------------------------------------------
# orchestration
# ---------------------------------------------------------------------------------------------
def _f64(x):
    return np.ascontiguousarray(x, dtype=np.float64)


class Interactions:
    """Neighbour lists and force evaluation for one set of spheres.

    ``params``: InteractionParams; ``geometry``: ContactGeometry. Arrays: ``pos``, ``vel`` (nsph, 3)
    float64 sphere centres and centre velocities; ``agg`` (nsph,) int64 agglomerate of each sphere.
    After each call the engaged springs are in ``contacts_ss`` (i, j, s) and ``contacts_sw``
    (i, surface id, s), each a tuple of arrays of the current length.
    Counters: ``n_builds`` (list rebuilds), ``n_kernel_calls`` (force/lubrication kernel launches).
    """

    def __init__(self, params, geometry):
        self.params = params
        self.geometry = geometry
        self.geom = geometry.as_array()
        p = params
        self.r_list = 2.0 * p.a + p.pair_gap_cutoff + p.skin
        self.wall_gap_list = p.wall_gap_cutoff + p.skin
        for d, L in enumerate((geometry.Lx, geometry.Ly, geometry.Lz)):
            if geometry.periodic[d] and not L > 2.0 * self.r_list:
                raise ValueError(f"periodic length {L} along axis {d} must exceed 2 r_list = {2 * self.r_list:g}")
        self.pairs = np.empty((0, 2), np.int64)
        self.wall_list = np.empty(0, np.int64)
        self._pos_ref = None
        self._agg_ref = None
        self.n_builds = 0
        self.n_kernel_calls = 0
        self._alloc_contacts(0, 0)

    def _alloc_contacts(self, npairs, nwall):
        self._ci = np.empty(max(npairs, 1), np.int64)
        self._cj = np.empty(max(npairs, 1), np.int64)
        self._cs = np.empty(max(npairs, 1))
        self._wi = np.empty(max(nwall * N_SURF, 1), np.int64)
        self._wq = np.empty(max(nwall * N_SURF, 1), np.int64)
        self._ws = np.empty(max(nwall * N_SURF, 1))
        self._nc_ss = 0
        self._nc_sw = 0

    @property
    def contacts_ss(self):
        n = self._nc_ss
        return self._ci[:n], self._cj[:n], self._cs[:n]

    @property
    def contacts_sw(self):
        n = self._nc_sw
        return self._wi[:n], self._wq[:n], self._ws[:n]

    def build(self, pos, agg):
        """Rebuild the pair and wall lists now."""
        p = self.params
        pos = _f64(pos)
        agg = np.ascontiguousarray(agg, dtype=np.int64)
        if p.pair_enabled:
            self.pairs = build_pair_list(pos, agg, self.geom, self.r_list)
        else:
            self.pairs = np.empty((0, 2), np.int64)
        if p.wall_enabled:
            self.wall_list = build_wall_list(pos, p.a, self.geom, self.wall_gap_list)
        else:
            self.wall_list = np.empty(0, np.int64)
        self._pos_ref = pos.copy()
        self._agg_ref = agg.copy()
        self.n_builds += 1
        self._alloc_contacts(self.pairs.shape[0], self.wall_list.shape[0])

    def update_neighbours(self, pos, agg):
        """Rebuild the lists if a sphere moved more than half the skin since the last build (or the
        spheres changed). Returns True when rebuilt."""
        ref = self._pos_ref
        if ref is None or ref.shape != pos.shape or not np.array_equal(self._agg_ref, agg):
            self.build(pos, agg)
            return True
        half = 0.5 * self.params.skin
        if max_displacement2(_f64(pos), ref, self.geom) > half * half:
            self.build(pos, agg)
            return True
        return False

    def forces(self, pos, vel, agg, f_soft, f_lub, explicit_lubrication=True):
        """Soft-sphere forces into ``f_soft`` and, if ``explicit_lubrication``, lubrication forces
        into ``f_lub`` (both (nsph, 3), overwritten). Returns a ContactStats."""
        p = self.params
        pos = _f64(pos)
        self.update_neighbours(pos, agg)
        f_soft[:] = 0.0
        if f_lub is not None:
            f_lub[:] = 0.0
        self._nc_ss = self._nc_sw = 0
        st = ContactStats()
        lub_ss = bool(explicit_lubrication and p.lubrication)
        lub_sw = bool(explicit_lubrication and p.lubrication_wall)
        if (lub_ss or lub_sw) and f_lub is None:
            raise ValueError("f_lub is needed for explicit lubrication")
        flub = f_lub if (lub_ss or lub_sw) else f_soft
        velf = _f64(vel) if (lub_ss or lub_sw) else pos
        if self.pairs.shape[0] and (p.soft_sphere or lub_ss):
            self.n_kernel_calls += 1
            ncon, mo, nl, en = pair_forces(
                pos, velf, self.pairs, self.geom, p.a, bool(p.soft_sphere), p.k, p.delta0_ss,
                lub_ss, p.c_lub, p.s0, p.delta, f_soft, flub, self._ci, self._cj, self._cs)
            self._nc_ss = ncon
            st.n_contacts_ss, st.max_overlap_ss, st.n_lub_ss, st.energy_ss = ncon, mo, nl, en
        if self.wall_list.shape[0] and (p.soft_sphere_wall or lub_sw):
            self.n_kernel_calls += 1
            ncon, mo, nl, en = wall_forces(
                pos, velf, self.wall_list, self.geom, p.a, bool(p.soft_sphere_wall), p.k, p.delta0_sw,
                lub_sw, p.c_lub_wall, p.s0, p.delta, f_soft, flub, self._wi, self._wq, self._ws)
            self._nc_sw = ncon
            st.n_contacts_sw, st.max_overlap_sw, st.n_lub_sw, st.energy_sw = ncon, mo, nl, en
        return st

    def implicit_lubrication(self, dt, pos, agg, arm, v_agg, w_agg, inv_mass, inv_inertia, impulse,
                             n_sweeps=1, scheme="gap-integral"):
        """Implicit lubrication over dt (see :func:`implicit_lubrication`): updates ``v_agg``,
        ``w_agg`` (nagg, 3) in place and adds the sphere impulses into ``impulse`` (nsph, 3).
        ``arm`` (nsph, 3) lever arms r_i - r_a; ``inv_mass`` (nagg,); ``inv_inertia`` (nagg, 3, 3).
        ``scheme``: ``"gap-integral"`` (default) or ``"frozen-gap"``. Returns the number of links."""
        p = self.params
        if scheme not in IMPLICIT_SCHEMES:
            raise ValueError(f"scheme = {scheme!r} is outside the allowed set {tuple(IMPLICIT_SCHEMES)}")
        if not (p.lubrication or p.lubrication_wall):
            return 0
        pos = _f64(pos)
        self.update_neighbours(pos, agg)
        if not (self.pairs.shape[0] and p.lubrication) and not (self.wall_list.shape[0] and p.lubrication_wall):
            return 0
        self.n_kernel_calls += 1
        return implicit_lubrication(
            float(dt), pos, np.ascontiguousarray(agg, dtype=np.int64), _f64(arm), self.pairs,
            self.wall_list, self.geom, p.a, bool(p.lubrication), p.c_lub, bool(p.lubrication_wall),
            p.c_lub_wall, p.s0, p.delta, v_agg, w_agg, _f64(inv_mass), _f64(inv_inertia),
            int(n_sweeps), IMPLICIT_SCHEMES[scheme], impulse)

    def wall_gaps(self, pos):
        """Gap of every sphere to every surface (nsph, N_SURF), +inf where a surface is absent."""
        pos = _f64(pos)
        out = np.empty((pos.shape[0], N_SURF))
        wall_gaps(pos, self.params.a, self.geom, out)
        return out
