"""Conversion from the dimensionless channel case to lattice units (the one place it happens).

Definitions (seed, "Flow System Definitions" and eq. 1): wall shear stress from the overall force
balance 4 H tau_w = H^2 f0, u_tau = sqrt(tau_w / rho), Re_w = u_tau H / nu, gamma_w = tau_w / mu.
With rho = 1 and the flow time scale T = 1/gamma_w in time steps these give

    nu = H^2 / (Re_w^2 T),   u_tau = H / (Re_w T),   f0 = 4 u_tau^2 / H.

The peak velocity of the empty square duct is u_max = 0.073671 f0 H^2 / mu = 0.29468 H / T
(Fourier-series solution), which sets the expected peak Mach number u_max sqrt(3).
"""
from dataclasses import dataclass, asdict
import math

from ..lbm import collision

#: u_mean and u_max of the laminar square duct in units of f0 H^2 / mu (Fourier series)
DUCT_UMEAN = 0.035144
DUCT_UMAX = 0.073671
MACH_CAP_DEFAULT = 0.1


class UnitsError(ValueError):
    """A case parameter outside its allowed range."""


def _require(cond, field, value, allowed):
    if not cond:
        raise UnitsError(f"{field} = {value!r} is outside the allowed range {allowed}")


@dataclass(frozen=True)
class ChannelUnits:
    """Lattice parameters of one channel case (all lattice units, rho = 1)."""

    Re_w: float
    a: float
    a_over_H: float
    L_over_H: float
    density_ratio: float
    h_over_H: float
    w_over_L: float
    contraction: str
    H: int
    L: int
    ridge_h: int
    ridge_w: int
    steps_per_shear_time: float
    nu: float
    mu: float
    u_tau: float
    tau_w: float
    f0: float
    gamma_w: float
    u_max_expected: float
    mach_expected: float
    mach_cap: float
    s_plus: float
    s_minus: float
    collision: str

    @property
    def force_unit(self):
        """mu gamma_w a^2, the scale of the normal contact force F_n* (lattice units)."""
        return self.mu * self.gamma_w * self.a ** 2

    @property
    def sphere_mass(self):
        """m0 = rho_s (4 pi / 3) a^3."""
        return self.density_ratio * 4.0 / 3.0 * math.pi * self.a ** 3

    def as_dict(self):
        return asdict(self)

    def table(self):
        """The derived parameters as an aligned text table."""
        rows = [
            ("H (fluid nodes across)", f"{self.H}"),
            ("L (nodes along x)", f"{self.L}"),
            ("a (sphere radius)", f"{self.a:g}"),
            ("ridge height h / width w (nodes)", f"{self.ridge_h} / {self.ridge_w} ({self.contraction})"),
            ("steps per 1/gamma_w", f"{self.steps_per_shear_time:g}"),
            ("nu = mu", f"{self.nu:.6g}"),
            ("f0 (body force)", f"{self.f0:.6g}"),
            ("tau_w", f"{self.tau_w:.6g}"),
            ("u_tau", f"{self.u_tau:.6g}"),
            ("gamma_w", f"{self.gamma_w:.6g}"),
            ("mu gamma_w a^2 (force unit)", f"{self.force_unit:.6g}"),
            ("expected u_max (empty duct)", f"{self.u_max_expected:.6g}"),
            ("expected peak Mach", f"{self.mach_expected:.4f} (cap {self.mach_cap:g})"),
            (f"collision {self.collision}: s+ / s-", f"{self.s_plus:.6g} / {self.s_minus:.6g}"),
            ("Re_w (eq. 1 check)", f"{0.5 * self.H ** 1.5 * self.f0 ** 0.5 / self.nu:.6g}"),
        ]
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


@dataclass(frozen=True)
class Channel:
    """The dimensionless channel of a case: wall Reynolds number (eq. 1 of the seed), sphere radius
    and length over H, density ratio rho_s / rho, ridge height over H, its width over L, and
    ``contraction`` (``one-sided`` | ``symmetric``)."""

    Re_w: float = 2.6
    a_over_H: float = 0.05
    L_over_H: float = 2.0
    density_ratio: float = 2.5
    h_over_H: float = 0.0
    w_over_L: float = 0.1
    contraction: str = "one-sided"


@dataclass(frozen=True)
class Resolution:
    """``resolution``: sphere radius a (lattice units), steps per 1/gamma_w, or the Mach number that sets them."""

    a: float = 6.0
    steps_per_shear_time: float = 1320.0
    mach: float | None = None


@dataclass(frozen=True)
class Collision:
    """``collision``: operator (``trt`` | ``bgk``) and the TRT magic parameter."""

    model: str = "trt"
    magic: float = collision.MAGIC_DEFAULT


def channel_units(channel=Channel(), resolution=Resolution(), coll=Collision(), mach_cap=MACH_CAP_DEFAULT):
    """Derive the lattice parameters of a channel case.

    ``resolution.a`` is the (hydrodynamic) sphere radius in lattice units and sets the resolution:
    H = a / a_over_H (rounded to whole nodes). The time resolution is either
    ``steps_per_shear_time`` (1/gamma_w in time steps) or, when ``resolution.mach`` is given, the
    number of steps that puts the expected peak Mach number at that target.
    Raises UnitsError naming the field and its allowed range.
    """
    Re_w, a_over_H, L_over_H = channel.Re_w, channel.a_over_H, channel.L_over_H
    density_ratio, h_over_H, w_over_L, contraction = (channel.density_ratio, channel.h_over_H, channel.w_over_L,
                                                      channel.contraction)
    a, steps_per_shear_time, mach_target = resolution.a, resolution.steps_per_shear_time, resolution.mach
    collision_model, magic = coll.model, coll.magic
    _require(Re_w > 0 and math.isfinite(Re_w), "Re_w", Re_w, "(0, inf)")
    _require(a > 0 and math.isfinite(a), "resolution.a", a, "(0, inf) lattice units")
    _require(0 < a_over_H < 0.5, "a_over_H", a_over_H, "(0, 0.5)")
    _require(L_over_H > 0, "L_over_H", L_over_H, "(0, inf)")
    _require(density_ratio > 0, "density_ratio", density_ratio, "(0, inf)")
    _require(0 <= h_over_H < 0.5, "h_over_H", h_over_H, "[0, 0.5)")
    _require(0 < w_over_L < 1, "w_over_L", w_over_L, "(0, 1)")
    _require(contraction in ("one-sided", "symmetric"), "contraction", contraction, "one-sided | symmetric")
    _require(0 < mach_cap < 0.5, "mach_cap", mach_cap, "(0, 0.5)")
    H = int(round(a / a_over_H))
    _require(H >= 4, "resolution.a", a, f"large enough that H = a / a_over_H >= 4 nodes (H = {a / a_over_H:.3g})")
    L = int(round(L_over_H * H))
    _require(L >= 2, "L_over_H", L_over_H, f"large enough that L >= 2 nodes (L = {L})")
    ridge_h = int(round(h_over_H * H))
    ridge_w = int(round(w_over_L * L))
    if h_over_H > 0:
        _require(ridge_h >= 1, "h_over_H", h_over_H,
                 f"resolved: the ridge must be at least 1 node high (h = {h_over_H * H:.3g} nodes at H = {H}); raise resolution.a")
        _require(ridge_w >= 1, "w_over_L", w_over_L,
                 f"resolved: the ridge must be at least 1 node wide (w = {w_over_L * L:.3g} nodes at L = {L}); raise resolution.a")
        open_gap = H - (2 if contraction == "symmetric" else 1) * ridge_h
        _require(open_gap >= 2, "h_over_H", h_over_H, f"small enough to leave an open gap of 2 nodes (gap = {open_gap})")
    if mach_target is not None:
        _require(0 < mach_target <= mach_cap, "resolution.mach", mach_target, f"(0, {mach_cap}]")
        steps_per_shear_time = math.sqrt(3.0) * 4.0 * DUCT_UMAX * H / mach_target
    T = float(steps_per_shear_time)
    _require(T > 0 and math.isfinite(T), "resolution.steps_per_shear_time", T, "(0, inf)")
    nu = H ** 2 / (Re_w ** 2 * T)
    u_tau = H / (Re_w * T)
    tau_w = u_tau ** 2
    f0 = 4.0 * tau_w / H
    gamma_w = tau_w / nu
    u_max = DUCT_UMAX * f0 * H ** 2 / nu
    mach = u_max * math.sqrt(3.0)
    if mach > mach_cap:
        T_min = math.sqrt(3.0) * 4.0 * DUCT_UMAX * H / mach_cap
        raise UnitsError(
            f"resolution.steps_per_shear_time = {T:g} gives an expected peak Mach number {mach:.3f} above the cap "
            f"{mach_cap:g}; allowed range: steps_per_shear_time >= {T_min:.0f} at H = {H}"
        )
    try:
        r = collision.rates(nu, collision_model, magic)
    except collision.CollisionError as err:
        raise UnitsError(f"resolution.steps_per_shear_time = {T:g} gives nu = {nu:.4g}: {err}") from None
    return ChannelUnits(
        Re_w=Re_w, a=float(a), a_over_H=a_over_H, L_over_H=L_over_H, density_ratio=density_ratio,
        h_over_H=h_over_H, w_over_L=w_over_L, contraction=contraction, H=H, L=L, ridge_h=ridge_h,
        ridge_w=ridge_w, steps_per_shear_time=T, nu=nu, mu=nu, u_tau=u_tau, tau_w=tau_w, f0=f0,
        gamma_w=gamma_w, u_max_expected=u_max, mach_expected=mach, mach_cap=mach_cap,
        s_plus=r.s_plus, s_minus=r.s_minus, collision=collision_model,
    )
