"""Typed settings of a case: the one reader of the validated case dict.

``case.validate`` checks a case against its schema and fills in the defaults; :func:`build` turns
the validated dict into frozen dataclasses, once, and makes the cross-field checks that need the
derived lattice parameters (``units.channel_units``: eq. 1 of the seed, the Mach number, the
relaxation rates, the ridge's resolution) and the radius calibration (``ibm.radius_table``).
Every object of a run (scene, fluid, immersed boundary, interactions, time loop, cost estimate,
workflow resources) is built from a :class:`Settings`; nothing after this module indexes the case
dict. ``Settings.case`` keeps the validated dict for what must reproduce it whole: the netCDF
attributes, the checkpoint's case hash and :func:`with_overrides`.

Entry points: :func:`load` (a YAML file), :func:`from_case` (a raw dict), :func:`with_overrides`
(a variant of a case). All raise ``case.CaseError`` naming the key and its allowed range.
"""
from dataclasses import dataclass, field
import copy
import math

from . import schema as case_mod
from . import units as units_mod
from .units import Collision, Resolution
from ..ibm import radius_table
from ..ibm.settings import ForcingSettings


@dataclass(frozen=True)
class Schedule:
    """``time``: spin-up and statistics window in units of 1/gamma_w."""

    spinup: float
    stats: float

    def steps(self, T):
        """(spin-up steps, total steps) at ``T`` steps per 1/gamma_w."""
        n_spinup = int(round(self.spinup * T))
        return n_spinup, n_spinup + int(round(self.stats * T))


@dataclass(frozen=True)
class Sampling:
    """``sampling``: time-series interval and snapshot times (1/gamma_w), the F_n* trace."""

    every: float
    snapshots: tuple
    trace_agglomerates: int
    trace_every: int


@dataclass(frozen=True)
class Statistics:
    """``statistics``: thresholds of the first-passage and crossing counts (units mu gamma_w a^2)
    and the length of the time blocks of the per-block statistics (1/gamma_w)."""

    thresholds: tuple
    block: float


@dataclass(frozen=True)
class BondStrengths:
    """``bonds``: strengths of the agglomerates' bonds (``inf``: no limit), F_n* units (the
    moment in ``mu gamma_w a^3``), in the order of ``particles.bonds.MODES``."""

    tensile: float = math.inf
    compressive: float = math.inf
    tangential: float = math.inf
    moment: float = math.inf

    @property
    def active(self):
        """Whether any bond can fail (else the case runs without the bond model)."""
        return any(math.isfinite(v) for v in self.as_tuple())

    def as_tuple(self):
        return (self.tensile, self.compressive, self.tangential, self.moment)


@dataclass(frozen=True)
class Checkpoint:
    """``checkpoint``: wall-clock seconds between checkpoints; keep the checkpoint of a finished case."""

    wall_interval: float
    keep: bool


@dataclass(frozen=True)
class IBM:
    """``ibm``: the forcing settings and the input radius of the spheres (``radius_table`` when
    ``calibrated``, else the hydrodynamic radius itself)."""

    forcing: ForcingSettings
    calibrated: bool
    a_input: float | None  # None where the scene has no spheres on a lattice
    inner: str = "lattice"  # the fluid inside the spheres: lattice | rigid (solver/ibm/ibm.py)


@dataclass(frozen=True)
class Interactions:
    """``interactions``: switches and parameters of lubrication (eqs A2/A3), soft-sphere springs
    (eq. A4) and the particle sub-stepping."""

    lubrication: bool
    lubrication_wall: bool
    prefactor: str
    s0_over_a: float
    delta_over_a: float
    soft_sphere: bool
    soft_sphere_wall: bool
    delta0_over_a: float
    delta0_wall_over_a: float
    stiffness_factor: float
    steps_per_contact: int

    def params(self, a, mu, u_tau, rho_s, fluid=True):
        """The ``InteractionParams`` in lattice units, or None when every interaction is off.
        ``fluid=False`` (a dry scene) turns the lubrication laws off."""
        from ..particles.params import InteractionParams  # the laws load with the run, not with validation

        p = InteractionParams(
            a=a, mu=mu, u_tau=u_tau, rho_s=rho_s, prefactor=self.prefactor,
            lubrication=self.lubrication and fluid, lubrication_wall=self.lubrication_wall and fluid,
            soft_sphere=self.soft_sphere, soft_sphere_wall=self.soft_sphere_wall, s0_over_a=self.s0_over_a,
            delta_over_a=self.delta_over_a, delta0_ss_over_a=self.delta0_over_a,
            delta0_sw_over_a=self.delta0_wall_over_a, stiffness_factor=self.stiffness_factor)
        if not (p.lubrication or p.lubrication_wall or p.soft_sphere or p.soft_sphere_wall):
            return None
        return p


@dataclass(frozen=True)
class Couette:
    """Scene ``couette``: particle Reynolds number, box (units of a), initial body axis, and the
    viscosity they give, nu = gamma a^2 / Re_p with gamma = 1 / steps_per_shear_time."""

    Re_p: float
    box_over_a: tuple
    initial_axis: tuple
    nu: float


@dataclass(frozen=True)
class PeriodicBox:
    """Scene ``periodic_box``: cube side (units of a), whether the sphere is held fixed."""

    box_over_a: float
    hold_fixed: bool


@dataclass(frozen=True)
class GranularBox:
    """Scene ``granular_box``: sphere count, box (units of a; None: the scene's default), r.m.s. speed / u_tau."""

    n_agglomerates: int
    box_over_a: tuple | None
    u_rms_over_utau: float


#: default boxes (units of a) of the validation scenes
SCENE_BOX_DEFAULTS = {"couette": (12.0, 12.0, 12.0), "periodic_box": 16.0 / 3.0}


@dataclass(frozen=True)
class Settings:
    """Everything a run reads of its case, typed. ``units`` are the channel's lattice parameters
    (``units.ChannelUnits``; None for ``couette``, which derives its own scales); the scene blocks
    ``couette``, ``periodic_box``, ``granular_box`` are set for their scene only."""

    scene: str
    agglomerate: str
    phi: float
    h_over_H: float
    contraction: str
    density_ratio: float
    backend: str
    precision: str
    mach_cap: float
    initial_flow: str
    initial_agglomerate_motion: str
    seed: int
    resolution: Resolution
    collision: Collision
    time: Schedule
    sampling: Sampling
    statistics: Statistics
    bonds: BondStrengths
    checkpoint: Checkpoint
    ibm: IBM
    interactions: Interactions
    units: units_mod.ChannelUnits | None
    couette: Couette | None = None
    periodic_box: PeriodicBox | None = None
    granular_box: GranularBox | None = None
    case: dict = field(default=None, repr=False, compare=False)  # the validated dict (read-only use)

    @property
    def has_spheres(self):
        """Whether the scene carries agglomerates (or single spheres)."""
        return self.agglomerate != "none"


def channel_units(case):
    """Lattice parameters (``units.ChannelUnits``) of a validated case's channel; CaseError naming the field."""
    res = case["resolution"]
    channel = units_mod.Channel(
        Re_w=case["Re_w"], a_over_H=case["a_over_H"], L_over_H=case["L_over_H"], density_ratio=case["density_ratio"],
        h_over_H=case["h_over_H"], w_over_L=case["w_over_L"], contraction=case["contraction"])
    try:
        return units_mod.channel_units(channel, Resolution(res["a"], res["steps_per_shear_time"], res["mach"]),
                                       Collision(case["collision"]["model"], case["collision"]["magic"]),
                                       case["mach_cap"])
    except units_mod.UnitsError as err:
        raise case_mod.CaseError(f"invalid case: {err}") from None


def _input_radius(forcing, calibrated, a, nu):
    """IBM input radius for hydrodynamic radius ``a`` at ``nu`` (the calibration table unless switched off)."""
    if not calibrated:
        return float(a)
    try:
        return radius_table.input_radius(a, nu, forcing)
    except radius_table.CalibrationError as err:
        raise case_mod.CaseError(f"ibm: {err}; set ibm.calibrated: false to use the input radius as given") from None


def build(case):
    """The ``Settings`` of a validated case dict (``case.validate``); raises CaseError for
    cross-field problems (lattice parameters, radius calibration)."""
    scene = case["scene"]
    units = channel_units(case) if scene != "couette" else None
    res = case["resolution"]
    s = case["ibm"]
    forcing = ForcingSettings(kernel=s["kernel"], n_iter=s["n_iter"], retraction=s["retraction"], warm_start=True)
    c = case["interactions"]
    box = case.get("box_over_a")
    scene_blocks = {}
    a, nu = (units.a, units.nu) if units is not None else (float(res["a"]), None)
    if scene == "couette":
        gamma = 1.0 / float(res["steps_per_shear_time"])
        nu = gamma * a * a / case["Re_p"]
        scene_blocks["couette"] = Couette(float(case["Re_p"]), tuple(box if box is not None else SCENE_BOX_DEFAULTS["couette"]),
                                          tuple(float(v) for v in case["initial_axis"]), nu)
    elif scene == "periodic_box":
        scene_blocks["periodic_box"] = PeriodicBox(float(box if box is not None else SCENE_BOX_DEFAULTS["periodic_box"]),
                                                   bool(case["hold_fixed"]))
    elif scene == "granular_box":
        scene_blocks["granular_box"] = GranularBox(int(case["n_agglomerates"]),
                                                   None if box is None else tuple(float(v) for v in box),
                                                   float(case["u_rms_over_utau"]))
    a_input = None  # spheres on a lattice only
    if case["agglomerate"] != "none" and scene != "granular_box":
        a_input = _input_radius(forcing, s["calibrated"], a, nu)
    return Settings(
        scene=scene, agglomerate=case["agglomerate"], phi=float(case["phi"]), h_over_H=float(case["h_over_H"]),
        contraction=case["contraction"], density_ratio=float(case["density_ratio"]), backend=case["backend"], precision=case["precision"],
        mach_cap=float(case["mach_cap"]), initial_flow=case["initial_flow"],
        initial_agglomerate_motion=case["initial_agglomerate_motion"], seed=int(case["seed"]),
        resolution=Resolution(float(res["a"]), float(res["steps_per_shear_time"]), res["mach"]),
        collision=Collision(case["collision"]["model"], float(case["collision"]["magic"])),
        time=Schedule(float(case["time"]["spinup"]), float(case["time"]["stats"])),
        sampling=Sampling(float(case["sampling"]["every"]), tuple(float(t) for t in case["sampling"]["snapshots"]),
                          int(case["sampling"]["trace_agglomerates"]), int(case["sampling"]["trace_every"])),
        statistics=Statistics(tuple(float(t) for t in case["statistics"]["thresholds"]), float(case["statistics"]["block"])),
        bonds=BondStrengths(**{k: float(v) for k, v in (case.get("bonds") or {}).items()}),
        checkpoint=Checkpoint(float(case["checkpoint"]["wall_interval"]), bool(case["checkpoint"]["keep"])),
        ibm=IBM(forcing, bool(s["calibrated"]), a_input, s["inner"]),
        interactions=Interactions(
            lubrication=bool(c["lubrication"]), lubrication_wall=bool(c["lubrication_wall"]), prefactor=c["prefactor"],
            s0_over_a=float(c["s0_over_a"]), delta_over_a=float(c["delta_over_a"]), soft_sphere=bool(c["soft_sphere"]),
            soft_sphere_wall=bool(c["soft_sphere_wall"]), delta0_over_a=float(c["delta0_over_a"]),
            delta0_wall_over_a=float(c["delta0_wall_over_a"]), stiffness_factor=float(c["stiffness_factor"]),
            steps_per_contact=int(c["steps_per_contact"])),
        units=units, case=copy.deepcopy(case), **scene_blocks)


def from_case(raw):
    """Validate a raw case dict (``case.validate``) and build its ``Settings``."""
    return build(case_mod.validate(raw))


def load(path):
    """Read, validate and build the case YAML file ``path``."""
    return build(case_mod.load(path))


def deep_merge(base, over):
    """A copy of ``base`` with ``over`` merged in: nested dicts merge key by key, anything else replaces."""
    out = copy.deepcopy(base)
    for key, value in (over or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def with_overrides(settings, over):
    """The settings of ``settings``'s case with the raw case keys ``over`` deep-merged in (validated again)."""
    return from_case(deep_merge(settings.case, over))
