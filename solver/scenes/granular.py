"""The dry scene ``granular_box``: single spheres in a closed box, no fluid.

This is the seed's own check of its collision model (Appendix, "Soft-Sphere Interactions"): a
granular gas with r.m.s. velocity u_tau, colliding through the soft-sphere springs of eq. A4 only
(no fluid, hence no lubrication), must keep its kinetic energy (elastic, frictionless collisions)
with overlaps of at most ~0.01 a. The physics lives in ``solver.particles.interactions``; this module
sets the scene up and integrates it (``GranularBox``); the one time loop records it
(``solver/run/dry.py``).

Integration: velocity Verlet (kick-drift-kick), symplectic, so the elastic energy of a linear spring
is returned to the spheres to O(dt^2) at the end of a contact. Default time step: 1/20 of the
sphere-wall contact half period pi sqrt(m0/k) (9.3 lattice steps in the seed case, so dt = 0.46);
a sphere-sphere contact (6.6 steps) is then resolved by ~14 steps.

Units: lattice units throughout (dx = dt_lattice = 1, fluid density 1). ``t_star = t gamma_w`` with
``gamma_w = u_tau^2 / nu`` (nu is not used otherwise).
"""
import math

import numpy as np

from ..particles import packing
from ..particles.interactions import ContactGeometry, InteractionParams, Interactions

DEFAULTS = {
    "n_spheres": 40,
    "box_over_a": [10.0, 10.0, 10.0],
    "a": 6.0,
    "density_ratio": 2.5,
    "u_tau": 0.034965,
    "nu": 1.61377,
    "u_rms_over_utau": 1.0,
    "seed": 1,
    "dt_over_half_period": 0.05,
    "min_initial_gap_over_a": 0.05,
    "skin_over_a": 0.25,
}

KIND_SS, KIND_SW = 0, 1


def resolve_params(params=None):
    """Defaults completed by ``params``; unknown keys are an error."""
    params = dict(params or {})
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown granular_box parameters {sorted(unknown)}; allowed: {sorted(DEFAULTS)}")
    p = {**DEFAULTS, **params}
    p["box_over_a"] = [float(v) for v in p["box_over_a"]]
    if len(p["box_over_a"]) != 3 or min(p["box_over_a"]) <= 2.0:
        raise ValueError(f"box_over_a = {p['box_over_a']!r} is outside the allowed range: three values > 2")
    if int(p["n_spheres"]) < 1:
        raise ValueError(f"n_spheres = {p['n_spheres']!r} is outside the allowed range [1, inf)")
    if not 0 < p["dt_over_half_period"] <= 0.2:
        raise ValueError(f"dt_over_half_period = {p['dt_over_half_period']!r} is outside the allowed range (0, 0.2]")
    return p


def random_positions(n, box, a, min_gap, rng):
    """Random non-overlapping placement of n spheres of radius a in the box (Lx, Ly, Lz), gaps of
    at least ``min_gap`` between spheres and to the walls (``solver/packing.py``). (n, 3)."""
    try:
        X, _ = packing.place("sphere", n, a, ContactGeometry.box(*box), rng, clearance=min_gap)
    except packing.PackingError as err:
        raise ValueError(f"could not place {n} spheres in the box {list(box)}: {err}; enlarge box_over_a") from None
    return X


def random_velocities(n, u_rms, rng):
    """Gaussian velocities with zero mean (for n > 1) scaled to sqrt(<|v|^2>) = u_rms. (n, 3)."""
    v = rng.standard_normal((n, 3))
    if n > 1:
        v -= v.mean(axis=0)
    v *= u_rms / math.sqrt(np.mean(np.sum(v * v, axis=1)))
    return v


def kinetic_theory_fraction_below(iparams, u_rms, threshold_over_a=0.01):
    """Predicted fraction of sphere-sphere and sphere-wall collisions whose largest overlap stays
    below ``threshold_over_a`` * a in a Maxwellian gas of single spheres with r.m.s. speed
    ``u_rms`` (component variance sigma^2 = u_rms^2/3), for the linear spring of eq. A4.

    A head-on approach at normal speed v compresses the spring by v sqrt(m_red/k) past the
    switch-on distance delta0, so the overlap stays below the threshold t when
    v < v_c = (delta0 + t) / sqrt(m_red / k) (m_red = m0/2 for a pair, m0 against a wall). The
    collision-weighted normal speed is Rayleigh distributed, P(v > v_c) = exp(-v_c^2 / (2 s^2)),
    with s^2 = 2 sigma^2 for a pair and sigma^2 against a wall. Returns (ss, sw)."""
    t = threshold_over_a * iparams.a
    k, m0 = iparams.k, iparams.m0
    sig2 = u_rms ** 2 / 3.0
    vc_ss2 = (iparams.delta0_ss + t) ** 2 * k / (0.5 * m0)
    vc_sw2 = (iparams.delta0_sw + t) ** 2 * k / m0
    return 1.0 - math.exp(-vc_ss2 / (4.0 * sig2)), 1.0 - math.exp(-vc_sw2 / (2.0 * sig2))


def stiffness_factor_for(iparams, u_rms, fraction=0.99, threshold_over_a=0.01):
    """The ``stiffness_factor`` (0.75 in the seed) for which a Maxwellian gas at r.m.s. speed
    ``u_rms`` keeps ``fraction`` of both sphere-sphere and sphere-wall overlaps below
    ``threshold_over_a`` * a (inverse of ``kinetic_theory_fraction_below``)."""
    t = threshold_over_a * iparams.a
    sig2 = u_rms ** 2 / 3.0
    ln = -math.log(1.0 - fraction)
    k_ss = 4.0 * sig2 * ln * 0.5 * iparams.m0 / (iparams.delta0_ss + t) ** 2
    k_sw = 2.0 * sig2 * ln * iparams.m0 / (iparams.delta0_sw + t) ** 2
    return max(k_ss, k_sw) * iparams.delta0_ss ** 2 / (iparams.u_tau ** 2 * iparams.m0)


class ContactEvents:
    """Collision events: a contact starts when a spring engages (s < delta0) and lasts while it stays
    engaged; each event keeps its kind (sphere-sphere or sphere-wall), start time and its largest
    overlap max(0, -s)/a."""

    def __init__(self, n_spheres, a):
        self.n = int(n_spheres)
        self.a = float(a)
        self.active = {}
        self.kind = []
        self.start = []
        self.max_overlap = []
        self.partners = []

    def update(self, t, contacts_ss, contacts_sw):
        new = {}
        for kind, (ii, jj, ss) in ((KIND_SS, contacts_ss), (KIND_SW, contacts_sw)):
            for i, j, s in zip(ii.tolist(), jj.tolist(), ss.tolist()):
                key = (kind, i, j)
                ev = self.active.get(key)
                if ev is None:
                    ev = len(self.kind)
                    self.kind.append(kind)
                    self.start.append(t)
                    self.max_overlap.append(0.0)
                    self.partners.append((i, j))
                ov = max(0.0, -s) / self.a
                if ov > self.max_overlap[ev]:
                    self.max_overlap[ev] = ov
                new[key] = ev
        self.active = new

    def count(self, kind=None):
        if kind is None:
            return len(self.kind)
        return sum(1 for k in self.kind if k == kind)


class GranularBox:
    """N single spheres in a box with six walls, soft-sphere collisions only, velocity Verlet.

    ``params``: see DEFAULTS; ``positions``, ``velocities`` (n, 3) override the random start.
    State: ``pos``, ``vel`` (n, 3), ``force`` (n, 3) at ``pos``, ``t`` (lattice time), ``stats``
    (ContactStats of the last force evaluation), ``events`` (ContactEvents).
    """

    def __init__(self, params=None, positions=None, velocities=None, iparams=None):
        p = resolve_params(params)
        self.p = p
        a = float(p["a"])
        self.box = np.array(p["box_over_a"]) * a
        rng = np.random.default_rng(p["seed"])
        n = int(p["n_spheres"]) if positions is None else len(positions)
        if positions is None:
            pos = random_positions(n, self.box, a, p["min_initial_gap_over_a"] * a, rng)
        else:
            pos = np.array(positions, dtype=np.float64).reshape(n, 3)
        if velocities is None:
            vel = random_velocities(n, p["u_rms_over_utau"] * p["u_tau"], rng)
        else:
            vel = np.array(velocities, dtype=np.float64).reshape(n, 3)
        self.geometry = ContactGeometry.box(*self.box)
        if iparams is None:
            iparams = InteractionParams(a=a, mu=float(p["nu"]), u_tau=float(p["u_tau"]),
                                        rho_s=float(p["density_ratio"]), lubrication=False,
                                        lubrication_wall=False, skin_over_a=float(p["skin_over_a"]))
        self.iparams = iparams
        self.inter = Interactions(self.iparams, self.geometry)
        self.m0 = self.iparams.m0
        self.dt = p["dt_over_half_period"] * self.iparams.contact_half_period_sw
        self.gamma_w = p["u_tau"] ** 2 / p["nu"]
        self.agg = np.arange(n, dtype=np.int64)
        self.pos = np.ascontiguousarray(pos)
        self.vel = np.ascontiguousarray(vel)
        self.force = np.zeros((n, 3))
        self.t = 0.0
        self.n_steps = 0
        self.events = ContactEvents(n, a)
        self._evaluate()

    @property
    def n(self):
        return self.pos.shape[0]

    def _evaluate(self):
        self.stats = self.inter.forces(self.pos, self.vel, self.agg, self.force, None,
                                       explicit_lubrication=False)
        self.events.update(self.t, self.inter.contacts_ss, self.inter.contacts_sw)

    def step(self):
        """One velocity-Verlet step of length dt."""
        h = 0.5 * self.dt / self.m0
        self.vel += h * self.force
        self.pos += self.dt * self.vel
        self.t += self.dt
        self.n_steps += 1
        self._evaluate()
        self.vel += h * self.force

    def kinetic_energy(self):
        return 0.5 * self.m0 * float(np.sum(self.vel * self.vel))

    def elastic_energy(self):
        return self.stats.elastic_energy


def overlap_statistics(ds, threshold=0.01):
    """Per kind ('ss', 'sw', 'all'): number of events, fraction with largest overlap below
    ``threshold`` (in units of a), largest overlap."""
    out = {}
    kind = ds["event_kind"].values
    ov = ds["event_max_overlap_over_a"].values
    for name, sel in (("ss", kind == KIND_SS), ("sw", kind == KIND_SW), ("all", np.ones_like(kind, bool))):
        x = ov[sel]
        out[name] = {
            "n_events": int(x.size),
            "fraction_below": float(np.mean(x < threshold)) if x.size else 1.0,
            "max_overlap_over_a": float(x.max()) if x.size else 0.0,
        }
    return out
