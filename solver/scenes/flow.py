"""What each ``scene`` of a case builds: geometry, fluid parameters, time and force scales, the
initial flow and the agglomerates. The time loop (``solver/run/loop.py``) is the same for all.

- ``channel``: the seed's square channel (periodic x, four walls, optional ridge), flow driven by
  the body force f0 of eq. 1, agglomerates placed at random (``solver/particles/packing.py``);
  from the developed flow they start, by default, moving and turning with it at their centres.
- ``couette``: simple shear between walls z = 0 and z = Lz moving at -U and +U along x, periodic
  in x and y; shear rate gamma = 1/T (T = ``resolution.steps_per_shear_time``), viscosity from
  ``Re_p = gamma a^2 / nu``; one free agglomerate at the centre with body axis ``initial_axis``;
  the fluid starts as the linear shear profile.
- ``periodic_box``: one sphere in a periodic cube of side ``box_over_a`` a, held fixed (or free),
  flow driven by a body force at particle Reynolds number 2aU/nu ~ 1e-3 (the Ladd calibration
  set-up, ``solver/ibm/calibration.py``); measures drag, superficial velocity and K = F/(6 pi mu a U).
"""
from dataclasses import dataclass, field
import math

import numpy as np

from ..ibm import calibration
from ..case import schema as case_mod
from ..lbm import collision
from ..lbm import geometry
from ..particles import interactions
from ..particles import packing
from ..particles import rigid
from ..validation.analytic import duct_profile, duct_velocity_and_rotation

@dataclass
class Scene:
    """Everything the time loop needs to know about one scene (lattice units)."""

    name: str
    geometry: geometry.Geometry
    nu: float
    body_force: tuple
    T: float  # time steps per unit of t_star
    force_unit: float  # mu gamma a^2, the unit of F_n*
    a: float
    mach_cap: float
    attrs: dict
    table: str
    kind: str | None = None
    X: np.ndarray | None = None  # agglomerate centres
    Q: np.ndarray | None = None  # orientations
    V: np.ndarray | None = None  # initial agglomerate velocities (None: at rest)
    W: np.ndarray | None = None  # initial angular velocities (None: at rest)
    fixed: bool = False
    interaction_params: interactions.InteractionParams | None = None
    initial_velocity: object = None  # callable(fluid) -> (3, n_fluid) or None (rest)
    phi_achieved: float = 0.0
    extras: list = field(default_factory=list)  # names of scene measurements


def developed_velocity(u, geo):
    """The developed empty-duct flow (Fourier series, ``duct_profile``) on the fluid nodes of the
    channel ``geo`` of units ``u``: velocity (3, n_fluid), streamwise only."""
    prof = np.broadcast_to(duct_profile(u.H, u.f0, u.mu)[:, :, None], (u.H, u.H, u.L))
    return _streamwise(prof[geo.fluid_mask])


def _streamwise(ux):
    """Velocity (3, n) with streamwise component ``ux`` (n,) and no cross-flow."""
    u = np.zeros((3, ux.size))
    u[0] = ux
    return u


def _table(rows):
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def channel(s):
    u = s.units
    geo = geometry.channel(u)
    sc = Scene("channel", geo, u.nu, (u.f0, 0.0, 0.0), u.steps_per_shear_time, u.force_unit, u.a,
               u.mach_cap, dict(u.as_dict()), u.table())
    if s.initial_flow == "developed":
        sc.initial_velocity = lambda fl: developed_velocity(u, geo)
    kind = s.agglomerate
    if kind != "none":
        cg = interactions.ContactGeometry.from_lattice(geo)
        n, phi = packing.count_for_fraction(s.phi, kind, u.a, geo.fluid_count)
        if n == 0:
            raise case_mod.CaseError(f"phi = {s.phi} gives no {kind} in this channel; raise phi (allowed range: > 0)")
        try:
            X, Q = packing.place(kind, n, u.a, cg, np.random.default_rng(s.seed))
        except packing.PackingError as err:
            raise case_mod.CaseError(f"phi = {s.phi}: {err}") from None
        sc.kind, sc.X, sc.Q, sc.phi_achieved = kind, X, Q, phi
        if s.initial_flow == "developed" and s.initial_agglomerate_motion == "flow":
            sc.V, sc.W = duct_velocity_and_rotation(X, u.H, u.f0, u.mu)
        sc.interaction_params = s.interactions.params(u.a, u.mu, u.u_tau, u.density_ratio * 1.0)
        sc.attrs.update(n_agglomerates=n, phi_achieved=phi)
        sc.table += "\n" + _table([("agglomerates", f"{n} {kind}s, phi achieved {phi:.4f}")])
    return sc


def couette(s):
    a = s.resolution.a
    T = s.resolution.steps_per_shear_time
    gamma = 1.0 / T
    Re_p, nu = s.couette.Re_p, s.couette.nu
    Lx, Ly, Lz = (float(v) * a for v in s.couette.box_over_a)
    nx, ny, nz = (int(round(v)) for v in (Lx, Ly, Lz))
    U = 0.5 * gamma * nz
    mach = U * math.sqrt(3.0)
    if mach > s.mach_cap:
        raise case_mod.CaseError(f"resolution.steps_per_shear_time = {T:g} gives a wall Mach number {mach:.3f} above "
                                 f"mach_cap {s.mach_cap}; allowed: steps_per_shear_time >= {0.5 * nz * math.sqrt(3) / s.mach_cap:.0f}")
    try:
        r = collision.rates(nu, s.collision.model, s.collision.magic)
    except collision.CollisionError as err:
        raise case_mod.CaseError(f"Re_p = {Re_p} and steps_per_shear_time = {T:g} give nu = {nu:.4g}: {err}") from None
    geo = geometry.Geometry(nx, ny, nz, (True, True, False), None, {"z-": (-U, 0.0, 0.0), "z+": (U, 0.0, 0.0)})
    attrs = dict(a=a, nu=nu, mu=nu, gamma=gamma, U_wall=U, nx=nx, ny=ny, nz=nz, Re_p=Re_p,
                 steps_per_shear_time=T, s_plus=r.s_plus, s_minus=r.s_minus)
    table = _table([("box (nodes)", f"{nx} x {ny} x {nz}"), ("a", f"{a:g}"), ("shear rate gamma", f"{gamma:.6g}"),
                    ("nu = mu", f"{nu:.6g}"), ("wall speed U", f"{U:.6g} (Mach {mach:.4f})"),
                    ("Re_p = gamma a^2 / nu", f"{Re_p:g}")])
    sc = Scene("couette", geo, nu, (0.0, 0.0, 0.0), T, nu * gamma * a * a, a, s.mach_cap, attrs, table)
    zc = np.arange(nz) + 0.5
    ux = np.broadcast_to((gamma * (zc - 0.5 * nz))[:, None, None], (nz, ny, nx))
    sc.initial_velocity = lambda fl: _streamwise(ux[geo.fluid_mask])
    kind = s.agglomerate if s.has_spheres else None
    if kind is not None:
        axis = np.asarray(s.couette.initial_axis, dtype=float)
        if not np.linalg.norm(axis) > 0:
            raise case_mod.CaseError("initial_axis = [0, 0, 0]: allowed: a non-zero vector")
        sc.kind = kind
        sc.X = np.array([[0.5 * nx, 0.5 * ny, 0.5 * nz]])
        sc.Q = rigid.quat_from_axis(axis / np.linalg.norm(axis))[None, :]
    return sc


def periodic_box(s):
    u = s.units  # the channel's nu and time scale at this resolution
    a = u.a
    L = int(round(s.periodic_box.box_over_a * a))
    phi = 4.0 / 3.0 * math.pi * a ** 3 / L ** 3
    K = calibration.drag_coefficient_sc(phi)
    U0 = 0.5e-3 * u.nu / a  # particle Reynolds number 2 a U / nu = 1e-3
    g = U0 * 6.0 * math.pi * u.nu * a * K / L ** 3
    geo = geometry.Geometry(L, L, L, (True, True, True))
    attrs = dict(a=a, nu=u.nu, mu=u.mu, L_box=L, phi_box=phi, K_sangani_acrivos=K, g=g,
                 steps_per_shear_time=u.steps_per_shear_time)
    table = _table([("box (nodes)", f"{L}^3, phi = {phi:.4f}"), ("a", f"{a:g}"), ("nu = mu", f"{u.nu:.6g}"),
                    ("body force g", f"{g:.6g}"), ("K (Sangani-Acrivos)", f"{K:.5f}")])
    sc = Scene("periodic_box", geo, u.nu, (g, 0.0, 0.0), u.steps_per_shear_time, u.force_unit, a, s.mach_cap,
               attrs, table)
    n_f = geo.fluid_count
    sc.initial_velocity = lambda fl: np.stack([np.full(n_f, U0), np.zeros(n_f), np.zeros(n_f)])
    sc.kind = "sphere"
    sc.X = np.array([calibration.default_centre(L)])
    sc.Q = np.array([[1.0, 0.0, 0.0, 0.0]])
    sc.fixed = s.periodic_box.hold_fixed
    sc.extras = ["drag_force", "superficial_velocity", "K"]
    return sc


BUILDERS = {"channel": channel, "couette": couette, "periodic_box": periodic_box}


def build(s):
    """The Scene of the ``settings.Settings`` ``s`` (granular_box has no fluid: see solver/scenes/granular.py)."""
    return BUILDERS[s.scene](s)

