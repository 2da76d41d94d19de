"""Parameters of the short-range laws in lattice units: radial lubrication (eqs A2/A3 of the seed,
prefactor choice of physics sheet section 4d) and the soft-sphere spring (eq. A4), with the
quantities derived from them (spring constant, cut-off gaps, contact durations, sub-steps), and the
lubrication laws handed to the kernels (``lubrication.LubLaw``)."""
from dataclasses import dataclass
import math

from . import squeeze
from .lubrication import NEGATIVE_RATE_LIMIT, LubLaw

#: prefactor C of the sphere-sphere lubrication law, eq. A3 (physics sheet section 4d)
PREFACTORS = {"classical": 1.5 * math.pi, "seed": 3.0 * math.pi}
#: the allowed ``prefactor`` values: eq. A3 with a prefactor of PREFACTORS, or ``"calibrated"``:
#: zeta = 3 pi mu a (lambda_exact - lambda_IBM) for s < 0.5 a (``squeeze.calibrated_table``)
PREFACTOR_CHOICES = (*PREFACTORS, "calibrated")
#: prefactor of the sphere-wall lubrication law (leading term of Brenner's sphere-plane result)
WALL_PREFACTOR = 6.0 * math.pi


@dataclass(frozen=True)
class InteractionParams:
    """Parameters of the lubrication and soft-sphere laws, from lattice quantities.

    ``a``: sphere radius, ``mu``: dynamic viscosity, ``u_tau``: wall-shear velocity, ``rho_s``:
    solid density (all lattice units, fluid density 1). Switches turn each interaction off;
    ``prefactor`` is ``"classical"`` (3 pi/2), ``"seed"`` (3 pi) or ``"calibrated"`` (the exact
    two-sphere law minus the resolved resistance of the immersed boundaries, tabulated for radii
    3 to 6; its cut-off is the table's, 0.5 a, not ``s0_over_a``). ``skin_over_a``: Verlet skin.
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
        if self.prefactor not in PREFACTOR_CHOICES:
            raise ValueError(f"prefactor = {self.prefactor!r} is outside the allowed set {PREFACTOR_CHOICES}")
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
        if self.calibrated and self.lubrication:
            self.pair_lub_law(True)        # radius outside the table: ValueError naming the option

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
    def calibrated(self):
        return self.prefactor == "calibrated"

    @property
    def c_lub(self):
        """C mu a^2 of the sphere-sphere lubrication law (eq. A3); for the calibrated law 3 pi mu a,
        the damping per unit of lambda."""
        if self.calibrated:
            return 3.0 * math.pi * self.mu * self.a
        return PREFACTORS[self.prefactor] * self.mu * self.a ** 2

    @property
    def pair_s0(self):
        """Cut-off gap of the sphere-sphere lubrication law: s0, or the calibrated table's top."""
        if self.calibrated:
            return squeeze.calibrated_table(float(self.a), float(self.delta_over_a))[3]
        return self.s0

    def pair_lub_law(self, on):
        """The sphere-sphere LubLaw for the kernels (switch ``on``)."""
        if self.calibrated:
            u0, du, dl, s_top = squeeze.calibrated_table(float(self.a), float(self.delta_over_a))
            rate = min(NEGATIVE_RATE_LIMIT * self.mu / self.a ** 2, 0.5)   # fluid density 1: nu = mu
            return LubLaw(bool(on), self.c_lub, s_top, self.delta, u0, du, dl, rate)
        return LubLaw(bool(on), self.c_lub, self.s0, self.delta)

    def wall_lub_law(self, on):
        """The sphere-wall LubLaw for the kernels (switch ``on``)."""
        return LubLaw(bool(on), self.c_lub_wall, self.s0, self.delta)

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
        return max(self.delta0_ss if self.soft_sphere else 0.0, self.pair_s0 if self.lubrication else 0.0)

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
        a sphere and a wall) is unstable at time step dt: zeta(s) dt W = 2 (eq. A3 only)."""
        if self.calibrated and not wall:
            raise ValueError("explicit_lubrication_critical_gap is defined for eq. A3, not prefactor = 'calibrated'")
        c = self.c_lub_wall if wall else self.c_lub
        W = (1.0 if wall else 2.0) / self.m0
        # c (1/s - 1/s0) = 2 / (dt W)
        return 1.0 / (2.0 / (dt * W * c) + 1.0 / self.s0)

    def as_dict(self):
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d.update(m0=self.m0, k=self.k, c_lub=self.c_lub, c_lub_wall=self.c_lub_wall, s0=self.s0,
                 delta=self.delta, delta0_ss=self.delta0_ss, delta0_sw=self.delta0_sw)
        return d
