"""The run of the dry ``granular_box`` scene on the one time loop (``timeloop.TimeLoop``).

The physics (single spheres in a closed box, soft-sphere springs of eq. A4 only, velocity Verlet)
is the scene's own, ``solver.scenes.granular.GranularBox``; this module records it. One step of
the loop is one Verlet step of length ``dt``; a record along ``time`` every ``sample_every`` steps
(and at the start and the end): kinetic and elastic energy, the largest overlap at the sample and
since the previous one, the cumulative collision events (total, sphere-sphere, sphere-wall), the
engaged contacts. Along ``event``, rewritten at each flush: kind (0 sphere-sphere, 1 sphere-wall),
start time and largest overlap of every collision event. ``t_star = t gamma_w`` with
``gamma_w = u_tau^2 / nu`` is the time coordinate, as in every scene.
"""
import hashlib
import json
import math
import os
import tempfile

import numpy as np
import xarray as xr
import yaml

from ..case import settings as settings_mod
from ..io import netcdf
from ..particles.interactions import SURFACE_NAMES
from ..scenes.granular import DEFAULTS, KIND_SS, GranularBox
from .timeloop import TimeLoop, case_hash

#: the time-series records (name, long_name, dtype) besides the time coordinates
_SERIES = (
    ("kinetic_energy_solids", "total kinetic energy of the spheres (lattice units)", np.float64),
    ("elastic_energy_solids", "elastic energy stored in engaged soft-sphere springs (lattice units)", np.float64),
    ("max_overlap_over_a", "largest overlap max(0, -s)/a over all contacts at the sample", np.float64),
    ("max_overlap_window_over_a", "largest overlap max(0, -s)/a over the steps since the previous sample", np.float64),
    ("collisions", "cumulative number of collision events started (sphere-sphere + sphere-wall)", np.int64),
    ("collisions_ss", "cumulative number of sphere-sphere collision events", np.int64),
    ("collisions_sw", "cumulative number of sphere-wall collision events", np.int64),
    ("contacts_active", "number of engaged soft-sphere springs", np.int64),
)


class GranularRun(TimeLoop):
    """The dry box ``box`` (``GranularBox``) for ``n_total`` Verlet steps, sampled every
    ``sample_every``, into ``out``; ``checkpoint`` (``settings.Checkpoint``) and ``key`` as for
    every ``TimeLoop``; ``case_attrs``: what the file says of the case besides the box."""

    def __init__(self, box, out, n_total, sample_every, checkpoint, key, case_attrs=None):
        super().__init__(out, checkpoint, key)
        self.box = box
        self.n_total = int(n_total)
        self.sample_every = max(1, int(sample_every))
        self.T = 1.0 / (box.gamma_w * box.dt)  # Verlet steps per 1/gamma_w
        self.snap_steps = []
        self.case_attrs = dict(case_attrs or {})
        self.window_max = 0.0

    @property
    def steps(self):
        return self.box.n_steps

    rate = None

    def header(self):
        b = self.box
        return (f"case: {self.out} (scene granular_box): {b.n} spheres, dt = {b.dt:.4g} lattice steps, "
                f"{self.n_total} Verlet steps, k = {b.iparams.k:.4g}")

    def initialise(self):
        pass

    def advance(self):
        self.box.step()
        self.window_max = max(self.window_max, self.box.stats.max_overlap)

    def sample(self):
        b, ev = self.box, self.box.events
        n_ss = ev.count(KIND_SS)
        values = (b.kinetic_energy(), b.elastic_energy(), b.stats.max_overlap, self.window_max,
                  len(ev.kind), n_ss, len(ev.kind) - n_ss, b.stats.n_contacts)
        self.writer.append("time", t_star=b.t * b.gamma_w, lattice_time=b.t,
                           **{name: v for (name, _, _), v in zip(_SERIES, values)})
        self.window_max = 0.0
        return None

    def snapshot(self):
        pass

    def finish(self):
        """The last step is always sampled."""
        if self.steps % self.sample_every:
            self.sample()

    # -- the file ---------------------------------------------------------------------------------
    def layout(self):
        lay = netcdf.Layout()
        lay.dim("time")
        lay.dim("event")
        lay.record("t_star", ("time",), "1", "time times the wall shear rate u_tau^2/nu")
        lay.record("lattice_time", ("time",), "1", "time (lattice time steps)")
        for name, long_name, dtype in _SERIES:
            lay.record(name, ("time",), "1", long_name, dtype)
        lay.record("event_kind", ("event",), "1", "collision kind: 0 sphere_sphere, 1 sphere_wall", np.int64)
        lay.record("event_start_time", ("event",), "1", "time at which the spring engaged (lattice time steps)")
        lay.record("event_max_overlap_over_a", ("event",), "1", "largest overlap max(0, -s)/a during the collision event")
        lay.time_coordinate("time", "t_star")
        return lay

    def attrs(self, status):
        b, ip = self.box, self.box.iparams
        a = {f"param_{k}": v for k, v in b.p.items()}
        a.update(
            scene="granular_box", integrator="velocity Verlet", dt=b.dt, n_steps=self.n_total, n_spheres=b.n,
            m0=ip.m0, k=ip.k, delta0_ss=ip.delta0_ss, delta0_sw=ip.delta0_sw,
            contact_half_period_ss=ip.contact_half_period_ss, contact_half_period_sw=ip.contact_half_period_sw,
            gamma_w=b.gamma_w, surfaces=" ".join(SURFACE_NAMES), verlet_steps_per_shear_time=self.T,
            wall_time_s=self.wall_s, status=status)
        a.update(self.case_attrs)
        return a

    def flush_variables(self, w):
        """Every collision event so far, from the first (their largest overlaps still grow)."""
        ev = self.box.events
        w.counts["event"] = 0
        w.append_block("event", event_kind=np.array(ev.kind, dtype=np.int64),
                       event_start_time=np.array(ev.start, dtype=np.float64),
                       event_max_overlap_over_a=np.array(ev.max_overlap, dtype=np.float64))

    # -- checkpoints ------------------------------------------------------------------------------
    def get_state(self):
        b, ev = self.box, self.box.events
        keys = sorted(ev.active)
        st = dict(pos=b.pos, vel=b.vel, force=b.force, t=np.array(b.t), n_steps=np.array(b.n_steps),
                  window_max=np.array(self.window_max), ev_kind=np.array(ev.kind, dtype=np.int64),
                  ev_start=np.array(ev.start, dtype=np.float64), ev_max=np.array(ev.max_overlap, dtype=np.float64),
                  ev_partners=np.array(ev.partners, dtype=np.int64).reshape(-1, 2),
                  ev_active=np.array(keys, dtype=np.int64).reshape(-1, 3),
                  ev_active_index=np.array([ev.active[k] for k in keys], dtype=np.int64))
        st.update({f"inter_{k}": v for k, v in b.inter.checkpoint_lists().items()})
        return {k: np.array(v) for k, v in st.items()}

    def set_state(self, st):
        b, ev = self.box, self.box.events
        b.pos[:], b.vel[:], b.force[:] = st["pos"], st["vel"], st["force"]
        b.t, b.n_steps = float(st["t"]), int(st["n_steps"])
        self.window_max = float(st["window_max"])
        ev.kind, ev.start = st["ev_kind"].tolist(), st["ev_start"].tolist()
        ev.max_overlap = st["ev_max"].tolist()
        ev.partners = [tuple(p) for p in st["ev_partners"].tolist()]
        ev.active = {tuple(k): int(i) for k, i in zip(st["ev_active"].tolist(), st["ev_active_index"].tolist())}
        b.inter.restore_lists({k[6:]: v for k, v in st.items() if k.startswith("inter_")})


def from_settings(settings, out):
    """The ``granular_box`` scene of the ``settings.Settings`` ``settings``: lattice scales from the
    case's channel units (a, u_tau, nu), soft-sphere parameters from its ``interactions`` block
    (no fluid, hence no lubrication), length ``time.spinup + time.stats`` in 1/gamma_w, samples
    every ``sampling.every``."""
    u, g = settings.units, settings.granular_box
    params = dict(n_spheres=g.n_agglomerates,
                  box_over_a=list(g.box_over_a) if g.box_over_a is not None else DEFAULTS["box_over_a"],
                  a=u.a, density_ratio=settings.density_ratio, u_tau=u.u_tau, nu=u.nu,
                  u_rms_over_utau=g.u_rms_over_utau, seed=settings.seed)
    ip = settings.interactions.params(u.a, u.mu, u.u_tau, settings.density_ratio, fluid=False)
    if ip is None:
        raise settings_mod.case_mod.CaseError("granular_box needs soft-sphere interactions; set interactions.soft_sphere: true")
    box = GranularBox(params, iparams=ip)
    duration = (settings.time.spinup + settings.time.stats) * u.steps_per_shear_time
    every = int(round(settings.sampling.every * u.steps_per_shear_time / box.dt))
    case_attrs = {f"case_{k}": v for k, v in netcdf.flatten(settings.case).items()}
    case_attrs.update(case_yaml=yaml.safe_dump(settings.case),
                      **{k: v for k, v in u.as_dict().items() if isinstance(v, (int, float, str))})
    return GranularRun(box, out, math.ceil(duration / box.dt), every, settings.checkpoint, case_hash(settings), case_attrs)


def run_granular_box(params=None, n_steps=None, duration=None, sample_every=50, positions=None, velocities=None,
                     iparams=None):
    """Run the dry granular box of ``params`` (``scenes.granular.DEFAULTS``) and return its file
    as an ``xarray.Dataset`` (loaded). ``n_steps`` (Verlet steps) or ``duration`` (lattice time
    units) sets the length; ``positions``, ``velocities``, ``iparams`` as for ``GranularBox``."""
    box = GranularBox(params, positions, velocities, iparams)
    if n_steps is None:
        if duration is None:
            raise ValueError("give n_steps or duration")
        n_steps = int(math.ceil(duration / box.dt))
    key = hashlib.sha256(json.dumps(box.p, sort_keys=True, default=str).encode()).hexdigest()[:16]
    with tempfile.TemporaryDirectory(prefix="granular_") as d:
        out = os.path.join(d, "granular_box.nc")
        GranularRun(box, out, n_steps, sample_every, settings_mod.Checkpoint(math.inf, False), key).run()
        with xr.open_dataset(out) as ds:
            return ds.load()
