"""The time loop of one case: setup, stepping, sampling, checkpoints, progress and failure.

The same loop serves every scene with a fluid (``solver/scenes/``): fluid step, immersed-boundary
coupling, interactions and rigid-body update (``solver/run/suspension.py``); at every step after the
spin-up the contact forces (eqs 3-4 and the split per contact point) feed the pooled F_n*
statistics (``solver/stats/contact_statistics.py``) and, for the traced agglomerates, the F_n* trace; every
``sampling.every`` 1/gamma_w a sample of the flow and of every contact is appended to the netCDF
file (``solver/io/netcdf.py``); field snapshots at the requested times; a checkpoint at a
wall-clock interval (the file is synced with it). A finished case removes its checkpoint unless
``checkpoint.keep``.
"""
import logging
import math
import os

import numpy as np
import yaml

from .. import __version__
from ..lbm import collision
from ..lbm import diagnostics
from .. import cuda as backends
from ..particles import bonds as bonds_mod
from ..particles import interactions
from ..io import netcdf
from ..case import settings as settings_mod
from ..stats import contact_statistics as statistics
from ..particles import rigid
from ..scenes import flow as scenes
from . import suspension
from .timeloop import SimulationError, TimeLoop, case_hash

log = logging.getLogger("solver")

__all__ = ["CaseRun", "SimulationError", "run_case", "warmup", "warmup_case"]


class CaseRun(TimeLoop):
    """One case with a fluid: the scene, the fluid, the agglomerates and what is recorded of them,
    on the one time loop (``timeloop.TimeLoop``)."""

    def __init__(self, settings, out):
        super().__init__(out, settings.checkpoint, case_hash(settings))
        self.settings = s = settings
        sc = self.scene = scenes.build(s)
        self.geometry = sc.geometry
        rates = collision.rates(sc.nu, s.collision.model, s.collision.magic)
        self.device = backends.check_backend(s.backend)  # before any compute: what the fluid runs on
        self.fluid = backends.make_fluid(s.backend, sc.geometry, rates, sc.body_force, np.dtype(s.precision))
        self.susp = self._suspension() if sc.kind else None
        T = self.T = sc.T
        self.n_spinup, self.n_total = s.time.steps(T)
        self.sample_every = max(1, int(round(s.sampling.every * T)))
        self.snap_steps = sorted({int(round(t * T)) for t in s.sampling.snapshots})
        if self.susp is not None:
            b = self.susp.bodies
            cagg, self.contact_spheres = suspension.contact_table(b)
            n_stats = self.n_total - self.n_spinup
            self.block_steps = max(1, int(round(s.statistics.block * T)))
            self.stats = statistics.ContactStatistics(cagg, b.n, list(s.statistics.thresholds), block_steps=self.block_steps,
                                                      n_blocks=max(1, -(-n_stats // self.block_steps)))
            self.n_parents = b.n
            # the agglomerates of the packing (the bodies change when they break)
            self.parent_kinds, self.sphere_parent = list(b.kinds), b.agg.copy()
            #: finite-strength bonds (None: every strength infinite, nothing of the bond model runs)
            self.bonds = bonds_mod.Bonds(self.contact_spheres, cagg, s.bonds.as_tuple()) if s.bonds.active else None
            self.trace_contacts = np.flatnonzero(cagg < s.sampling.trace_agglomerates).astype(np.int64)
            self.trace_every = s.sampling.trace_every
            self.trace_buf = []
            self.collisions_at_spinup = 0
            self._contacts_at = -1

    def _suspension(self):
        sc, s = self.scene, self.settings
        geo = sc.geometry
        bodies = rigid.Agglomerates.create(sc.kind, sc.X, sc.Q, sc.a, s.density_ratio,
                                           Lx=float(geo.nx) if geo.periodic[0] else 0.0, v=sc.V, omega=sc.W)
        a_in = s.ibm.a_input
        ib = backends.make_ibm(s.backend, self.fluid, a_in, s.ibm.forcing, inner=s.ibm.inner)
        sc.attrs.update(a_input=a_in, ibm_markers_per_sphere=ib.n_markers)
        sc.table += f"\n  IBM: input radius {a_in:.4f} for a = {sc.a:g}, {ib.n_markers} markers per sphere"
        inter = None
        if sc.interaction_params is not None:
            inter = interactions.Interactions(sc.interaction_params, interactions.ContactGeometry.from_lattice(geo))
        return suspension.Suspension(self.fluid, bodies, ib, inter,
                                     steps_per_contact=s.interactions.steps_per_contact, fixed=sc.fixed)

    # -- output layout ------------------------------------------------------------------------
    def layout(self):
        """Dimensions and variables of the output file (``solver/io/netcdf.py``)."""
        lay = netcdf.Layout()
        lay.dim("time")
        lay.dim("snapshot")
        t, L = ("time",), "1"  # lattice quantities carry units "1"; their long_name says "lattice units"
        lay.record("t_star", t, "1", "time t gamma_w")
        lay.record("step", t, "1", "lattice time step", np.int64)
        lay.record("u_bulk", t, L, "mean streamwise velocity over the fluid volume (lattice units)")
        lay.record("u_max", t, L, "peak fluid speed (lattice units)")
        lay.record("mach_max", t, "1", "peak Mach number |u| sqrt(3)")
        lay.record("mass", t, L, "total fluid mass (lattice units)")
        lay.coord("vec", np.array(["x", "y", "z"]), "1", "Cartesian component")
        lay.record("wall_force", t + ("vec",), L, "force of the fluid on the walls, momentum exchange (lattice units)")
        if self.susp is not None:
            self._layout_particles(lay)
        for name in self.scene.extras:
            lay.record(name, t, *{
                "drag_force": (L, "hydrodynamic force on the sphere along the flow (lattice units)"),
                "superficial_velocity": (L, "mean velocity over all nodes, volume flux per area (lattice units)"),
                "K": ("1", "drag over Stokes drag F / (6 pi mu a U)")}[name])
        geo = self.geometry
        lay.coord("z", np.arange(geo.nz) + 0.5, L, "wall-normal node position (lattice units)")
        lay.coord("x", np.arange(geo.nx) + 0.5, L, "streamwise node position (lattice units)")
        lay.record("snapshot_t_star", ("snapshot",), "1", "time of the snapshot, t gamma_w")
        lay.record("snapshot_velocity", ("snapshot", "vec", "z", "x"), L,
                   "fluid velocity on the centre plane y = ny/2 (lattice units)", np.float32)
        lay.record("snapshot_deformation_rate", ("snapshot", "z", "x"), L,
                   "deformation rate (2 d_ij d_ij)^(1/2) on the centre plane y = ny/2 (lattice units)", np.float32)
        if self.susp is not None:
            lay.record("snapshot_sphere_position", ("snapshot", "sphere", "vec"), L,
                       "sphere centres at the snapshot (lattice units)")
        lay.time_coordinate("time", "t_star")
        lay.time_coordinate("snapshot", "snapshot_t_star")
        return lay

    def _layout_particles(self, lay):
        st = self.stats
        t, L = ("time",), "1"
        lay.static("agglomerate_kind", ("agglomerate",), np.array(self.parent_kinds, dtype=object), "1", "agglomerate type")
        lay.static("sphere_agglomerate", ("sphere",), self.sphere_parent, "1", "agglomerate of each primary sphere")
        lay.static("contact_agglomerate", ("contact",), st.contact_agg, "1", "agglomerate of each contact point")
        lay.static("contact_spheres", ("contact", "pair"), self.contact_spheres, "1",
                   "spheres i, j of each contact (force of j on i; normal from i to j)")
        lay.coord("quat", np.array(["w", "x", "y", "z"]), "1", "unit quaternion component")
        A, S, C = t + ("agglomerate", "vec"), t + ("sphere", "vec"), t + ("contact",)
        lay.record("Fn_star", C, "1", "normal contact force F_n / (mu gamma_w a^2), tensile positive", np.float32)
        lay.record("contact_force_star", C + ("vec",), "1", "contact force (of sphere j on i) / (mu gamma_w a^2)", np.float32)
        lay.record("contact_torque_star", C + ("vec",), "1", "contact torque / (mu gamma_w a^3)", np.float32)
        lay.record("agglomerate_position", A, L, "agglomerate centre of mass (lattice units)")
        lay.record("agglomerate_velocity", A, L, "agglomerate velocity (lattice units)")
        lay.record("agglomerate_angular_velocity", A, L, "agglomerate angular velocity (lattice units)")
        lay.record("agglomerate_orientation", t + ("agglomerate", "quat"), "1", "orientation quaternion, body to world")
        lay.record("sphere_hydrodynamic_force", S, L, "hydrodynamic force on each primary sphere (lattice units)", np.float32)
        lay.record("sphere_hydrodynamic_torque", S, L,
                   "hydrodynamic torque on each primary sphere about its centre (lattice units)", np.float32)
        lay.record("kinetic_energy_solids", t, L, "kinetic energy of all agglomerates (lattice units)")
        lay.record("collisions", t, "1", "contact events (soft-sphere springs engaging) since the start", np.int64)
        lay.record("active_collisions", t, "1", "soft-sphere contacts engaged at the sample", np.int64)
        lay.record("max_overlap_over_a", t, "1", "largest sphere overlap / a since the previous sample")
        lay.record("contact_residual", t, "1", "largest residual of the per-contact split / (mu gamma_w a^2)")
        lay.coord("Fn_star_bin", 0.5 * (st.edges[1:] + st.edges[:-1]), "1", "centre of the F_n* histogram bin")
        lay.static("Fn_star_bin_edges", ("Fn_star_edge",), st.edges, "1", "edges of the F_n* histogram bins")
        lay.coord("threshold", st.thresholds, "1", "F_n* threshold of the first-passage and crossing counts")
        lay.coord("block", (self.n_spinup + self.block_steps * np.arange(st.n_blocks)) / self.T, "1",
                  "t* at the start of the time block of the statistics window")
        if self.bonds is not None:
            self.bonds.declare(lay)
        lay.dim("trace_time")
        lay.static("trace_contact", ("trace_contact",), self.trace_contacts, "1",
                   "contact index (along contact) of each traced contact")
        lay.record("trace_t_star", ("trace_time",), "1", "time of the trace record, t gamma_w")
        lay.record("trace_Fn_star", ("trace_time", "trace_contact"), "1",
                   "F_n* of the traced contacts at every trace step", np.float32)
        lay.time_coordinate("trace_time", "trace_t_star")

    def attrs(self, status):
        a = {f"case_{k}": v for k, v in netcdf.flatten(self.settings.case).items()}
        a.update(self.scene.attrs)
        a.update(
            scene=self.scene.name, backend_device=self.device, **backends.placement(self.settings.backend, self.device),
            steps_per_shear_time=self.T, spinup_end_t_star=self.n_spinup / self.T,
            force_unit=self.scene.force_unit, fluid_nodes=self.geometry.fluid_count, code_version=__version__,
            wall_time_s=self.wall_s, mlups=self.mlups, status=status, case_yaml=yaml.safe_dump(self.settings.case),
            units_note="dimensional values in lattice units (dx = dt = rho0 = 1), stored with units '1'")
        if self.susp is not None:
            a.update(particle_sub_steps=self.susp.sub_steps_taken, stats_steps=self.stats.steps,
                     stats_t_star=self.stats.steps / self.T)
        return a

    @property
    def steps(self):
        """Steps done (the fluid's time)."""
        return self.fluid.time

    @property
    def mlups(self):
        steps = self.fluid.time - self._t_start
        return steps * self.geometry.fluid_count / self.wall_s / 1e6 if self.wall_s > 0 else 0.0

    rate = mlups

    def header(self):
        return f"case: {self.out} (scene {self.scene.name})\nlattice parameters:\n{self.scene.table}"

    # -- state, checkpoints and files --------------------------------------------------------
    def initialise(self):
        init = self.scene.initial_velocity
        if init is not None:
            u = init(self.fluid)
            self.fluid.initialise(np.ones(u.shape[1]), u)

    def get_state(self):
        """The arrays of a checkpoint: the populations as the fluid hands them over, the bodies
        and interactions, the statistics and the bonds."""
        arrays = dict(self.fluid.get_state())
        if self.susp is not None:
            arrays.update({f"susp__{k}": v for k, v in self.susp.get_state().items()})
            arrays.update({f"stats__{k}": v for k, v in self.stats.get_state().items()})
            if self.bonds is not None:
                arrays.update(self.bonds.get_state())
            arrays["collisions_at_spinup"] = np.array(self.collisions_at_spinup)
        return arrays

    def set_state(self, state):
        self.fluid.set_state(state)
        if self.susp is not None:
            self.susp.set_state({k[6:]: v for k, v in state.items() if k.startswith("susp__")})
            self.stats.set_state({k[7:]: v for k, v in state.items() if k.startswith("stats__")})
            if self.bonds is not None:
                self.bonds.set_state(state)
            self.collisions_at_spinup = int(state["collisions_at_spinup"])

    def flush_variables(self, w):
        """Buffered trace records and the running statistics into the file."""
        if self.susp is not None:
            if self.trace_buf:
                t, v = zip(*self.trace_buf)
                w.append_block("trace_time", trace_t_star=np.array(t), trace_Fn_star=np.array(v))
                self.trace_buf.clear()
            extra = self.bonds.variables(self.T) if self.bonds is not None else []
            for name, dims, values, units, long_name in self.stats.variables() + extra:
                w.put(name, dims, values, units, long_name)
            w.put("collisions_stats", (), np.int64(self.susp.collisions - self.collisions_at_spinup
                                                  if self.fluid.time > self.n_spinup else 0), "1",
                  "contact events (soft-sphere springs engaging) in the statistics window")

    # -- sampling -----------------------------------------------------------------------------
    def check(self, s):
        fl = self.fluid
        t_star = fl.time / self.T
        if not (math.isfinite(s.mass) and math.isfinite(s.u_max)):
            raise SimulationError(f"non-finite flow field at step {fl.time} (t* = {t_star:.3f}), first seen near "
                                  f"node (x, y, z) = {s.where_max}")
        if s.mach_max > self.scene.mach_cap:
            raise SimulationError(f"peak Mach number {s.mach_max:.4f} exceeds the cap {self.scene.mach_cap:g} at step "
                                  f"{fl.time} (t* = {t_star:.3f}) at node (x, y, z) = {s.where_max}")

    def sample(self):
        fl = self.fluid
        s = diagnostics.summary(fl)
        self.check(s)
        row = dict(t_star=fl.time / self.T, step=fl.time, u_bulk=s.u_bulk, u_max=s.u_max, mach_max=s.mach_max,
                   mass=s.mass, wall_force=diagnostics.wall_force(fl))
        if self.susp is not None:
            row.update(self._sample_particles())
        if self.scene.extras:
            row.update(self._sample_box(s))
        self.writer.append("time", **row)
        return s.mach_max

    def contact_forces(self):
        """Per-contact normal force, force and torque vectors of the current step, in force units
        of the case (eqs 3-4 and the split per contact point), computed once per step."""
        if self._contacts_at != self.fluid.time:
            sp = self.susp
            Fc, Tc, per_kind = sp.contact_loads()
            Fn, Fv, Tv = suspension.gather_contacts(per_kind, self.stats.contact_agg, self.n_parents)
            resid = max((float(cl.residual.max()) for _, cl in per_kind.values() if cl.residual.size), default=0.0)
            if self.bonds is not None:
                resid = max(resid, self.bonds.split_fragments(sp.bodies, Fc, Tc, Fn, Fv, Tv))
            fu = self.scene.force_unit
            self._contacts = (Fn / fu, Fv / fu, Tv / (fu * sp.bodies.a), resid / fu)
            self._contacts_at = self.fluid.time
        return self._contacts

    def _sample_particles(self):
        sp = self.susp
        b = sp.bodies
        Fn, Fv, Tv, resid = self.contact_forces()
        x, v, w, q = b.parent_motion(self.n_parents)
        row = dict(
            Fn_star=Fn, contact_force_star=Fv, contact_torque_star=Tv, agglomerate_position=x,
            agglomerate_velocity=v, agglomerate_angular_velocity=w, agglomerate_orientation=q,
            sphere_hydrodynamic_force=sp.Fh, sphere_hydrodynamic_torque=sp.Th,
            kinetic_energy_solids=float(b.kinetic_energy().sum()), collisions=sp.collisions,
            active_collisions=sp.active_contacts, max_overlap_over_a=sp.max_overlap, contact_residual=resid)
        sp.max_overlap = 0.0
        if self.bonds is not None:
            row.update(self.bonds.record(b))
        return row

    def per_step(self):
        """What is recorded at every step: the pooled F_n* statistics after the spin-up and the trace."""
        fl = self.fluid
        if fl.time == self.n_spinup:  # the window's collisions are counted from the end of this step
            self.collisions_at_spinup = self.susp.collisions
        in_stats = fl.time > self.n_spinup
        traced = self.trace_contacts.size and fl.time % self.trace_every == 0
        if not (in_stats or traced):
            return
        Fn = self.contact_forces()[0]
        t_star = fl.time / self.T
        if in_stats:
            self.stats.add(Fn, t_star, self.susp.collisions - self.collisions_at_spinup)
            if self.bonds is not None:
                self._break_bonds()
        if traced:
            self.trace_buf.append((t_star, Fn[self.trace_contacts].astype(np.float32)))

    def _break_bonds(self):
        """The bond model's step (``particles.bonds``): failures under this step's loads, the
        bodies regrouped. The loads of the failing bonds stay those of this step (in the
        statistics); from the next step they are NaN."""
        geo = self.geometry
        f = self.bonds.step(self.susp.bodies, self.contact_forces()[:3], self.fluid.time,
                            float(geo.nx) if geo.periodic[0] else 0.0)
        if f.rows.size == 0:
            return
        log.info("step %d (t* = %.3f): %d bond(s) failed (%s); %d rigid bodies", self.fluid.time,
                 self.fluid.time / self.T, f.rows.size, f.describe(), self.susp.bodies.n)

    def _sample_box(self, s):
        sp = self.susp
        g = self.fluid.body_force[0]
        n = self.geometry.fluid_count
        Fd = float(sp.Fh[0, 0])
        # Guo velocity with the body force and the sphere's last forcing (the fluid gets the IBM force)
        U = s.u_bulk - 0.5 * g + 0.5 * (g * n + float(sp.ibm.total_force[0])) / n
        a = self.scene.a
        return dict(drag_force=Fd, superficial_velocity=U, K=Fd / (6 * math.pi * self.scene.nu * a * U) if U else 0.0)

    def snapshot(self):
        U, G = diagnostics.plane_fields(self.fluid, self.geometry.ny // 2)
        spheres = {} if self.susp is None else {"snapshot_sphere_position": self.susp.bodies.r}
        self.writer.append("snapshot", snapshot_t_star=self.fluid.time / self.T, snapshot_velocity=U,
                           snapshot_deformation_rate=G, **spheres)

    # -- the loop -----------------------------------------------------------------------------
    def advance(self):
        if self.susp is not None:
            try:
                self.susp.step()
            except suspension.LostParticle as err:
                raise SimulationError(f"lost particle at step {self.fluid.time} (t* = {self.fluid.time / self.T:.3f}): {err}") from None
            self.per_step()
        else:
            self.fluid.step()

    def finish(self):
        """A complete run ends with the checks of a sample, also between samples."""
        if self.fluid.time % self.sample_every:
            self.check(diagnostics.summary(self.fluid))


def run_case(settings, out, resume=False, stop_after_steps=None):
    """Run the case of ``settings`` (``settings.Settings``) and write ``out`` (netCDF)."""
    if settings.scene == "granular_box":
        from . import dry

        run = dry.from_settings(settings, out)
    else:
        run = CaseRun(settings, out)
    return run.run(resume=resume, stop_after_steps=stop_after_steps)


#: the tiny grid and run of a kernel warm-up (``warmup_case``)
_WARMUP_T = 100.0


def warmup_case(settings):
    """A tiny copy of a channel case that runs every kernel the case uses: the same scene,
    agglomerate type, precision, contraction and interaction switches on a 15 x 15 x 30 grid,
    with a spin-up and a statistics window of a few steps each, one sample and one snapshot."""
    T = _WARMUP_T
    over = dict(a_over_H=0.2, L_over_H=2.0, mach_cap=0.2, resolution={"a": 3, "steps_per_shear_time": T, "mach": None},
                time={"spinup": 3 / T, "stats": 3 / T}, ibm={"calibrated": False},
                sampling={"every": 3 / T, "snapshots": [6 / T], "trace_agglomerates": 1, "trace_every": 1},
                checkpoint={"keep": False}, initial_flow="developed")
    if settings.has_spheres:
        over["phi"] = 0.1 if settings.agglomerate in ("sphere", "doublet") else 0.15
    if settings.h_over_H > 0:
        over["h_over_H"] = 0.2
    return settings_mod.with_overrides(settings, over)


def warmup(cases, workdir):
    """Compile (into numba's on-disk cache) every kernel the given cases (``settings.Settings``)
    use, once per distinct combination of scene, agglomerate type, precision and contraction;
    returns the combinations run."""
    done = []
    for s in cases:
        if s.scene != "channel":
            continue
        key = (s.agglomerate, s.precision, s.h_over_H > 0)
        if key in done:
            continue
        out = os.path.join(workdir, f"warmup_{len(done)}.nc")
        CaseRun(warmup_case(s), out).run()
        os.remove(out)
        done.append(key)
    return done
