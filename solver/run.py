"""The time loop of one case: setup, stepping, sampling, checkpoints, progress and failure.

The same loop serves every scene with a fluid (``solver/scenes.py``): fluid step, immersed-boundary
coupling, interactions and rigid-body update (``solver/suspension.py``), samples of the flow and of
the contact forces (eqs 3-4 and the split per contact point) every ``sampling.every`` 1/gamma,
field snapshots at the requested times, a checkpoint at a wall-clock interval and at the end.
"""
import hashlib
import json
import logging
import math
import os
import sys
import time

import numpy as np

from . import __version__
from .lbm import collision
from .lbm import diagnostics
from .lbm import fluid as fluid_mod
from .ibm import ibm
from .particles import interactions
from .io import netcdf as output
from .particles import rigid
from .scenes import flow as scenes
from . import suspension

log = logging.getLogger("solver")

#: bins of the F_n* histogram collected after the spin-up (outside counts go to the end bins)
FN_EDGES = np.linspace(-200.0, 200.0, 801)


class SimulationError(RuntimeError):
    """The run went unstable or lost track of its state."""


def _case_hash(case):
    return hashlib.sha256(json.dumps(case, sort_keys=True).encode()).hexdigest()[:16]


class Progress:
    """Progress bar on a terminal (tqdm), log lines otherwise."""

    def __init__(self, total, initial, every_s=10.0):
        self.total, self.every_s = total, every_s
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.start_step = initial
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True)

    def update(self, step, t_star, mlups, mach):
        now = time.perf_counter()
        done = step - self.start_step
        eta = (self.total - step) * (now - self.t0) / done if done else float("nan")
        if self.bar is not None:
            self.bar.n = step
            self.bar.set_postfix_str(f"t*={t_star:.2f} MLUPS={mlups:.0f} Ma={mach:.4f}", refresh=True)
        elif now - self.last >= self.every_s or step == self.total:
            self.last = now
            log.info("step %d/%d  t*=%.3f  ETA %.0f s  MLUPS %.1f  peak Mach %.4f",
                     step, self.total, t_star, eta, mlups, mach)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class CaseRun:
    """One case with a fluid: the scene, the fluid, the agglomerates, samples and checkpoints."""

    def __init__(self, case, out):
        self.case = case
        self.out = out
        self.ckpt = f"{out}.ckpt.npz"
        sc = self.scene = scenes.build(case)
        self.geometry = sc.geometry
        rates = collision.rates(sc.nu, case["collision"]["model"], case["collision"]["magic"])
        self.fluid = fluid_mod.Fluid(sc.geometry, rates, sc.body_force, np.dtype(case["precision"]))
        self.susp = self._suspension() if sc.kind else None
        T = self.T = sc.T
        self.n_spinup = int(round(case["time"]["spinup"] * T))
        self.n_total = self.n_spinup + int(round(case["time"]["stats"] * T))
        self.sample_every = max(1, int(round(case["sampling"]["every"] * T)))
        self.snap_steps = sorted({int(round(t * T)) for t in case["sampling"]["snapshots"]})
        self.series = self._declare()
        self.wall_s = 0.0
        self._t_start = 0

    def _suspension(self):
        sc, case = self.scene, self.case
        geo = sc.geometry
        bodies = rigid.Agglomerates.create(sc.kind, sc.X, sc.Q, sc.a, case["density_ratio"],
                                           Lx=float(geo.nx) if geo.periodic[0] else 0.0)
        a_in = scenes.input_radius(case, sc.a, sc.nu)
        s = case["ibm"]
        ib = ibm.IBM(self.fluid, a_in, n_iter=s["n_iter"], kernel=s["kernel"], retraction=s["retraction"])
        sc.attrs.update(a_input=a_in, ibm_markers_per_sphere=ib.n_markers)
        sc.table += f"\n  IBM: input radius {a_in:.4f} for a = {sc.a:g}, {ib.n_markers} markers per sphere"
        inter = None
        if sc.interaction_params is not None:
            inter = interactions.Interactions(sc.interaction_params, interactions.ContactGeometry.from_lattice(geo))
        return suspension.Suspension(self.fluid, bodies, ib, inter,
                                     steps_per_contact=case["interactions"]["steps_per_contact"], fixed=sc.fixed)

    # -- output layout ------------------------------------------------------------------------
    def _declare(self):
        s = output.Series()
        t = ("time",)
        s.declare("t_star", t, "1", "time in units of the shear time (t gamma)")
        s.declare("step", t, "1", "lattice time step")
        s.declare("u_bulk", t, "lattice units", "mean streamwise velocity over the fluid volume")
        s.declare("u_max", t, "lattice units", "peak fluid speed")
        s.declare("mach_max", t, "1", "peak Mach number |u| sqrt(3)")
        s.declare("mass", t, "lattice units", "total fluid mass")
        s.declare("wall_force", ("time", "vec"), "lattice units", "force of the fluid on the walls (momentum exchange)")
        s.coord("vec", ["x", "y", "z"], "1", "Cartesian component")
        if self.susp is not None:
            b = self.susp.bodies
            cagg, csph = suspension.contact_table(b)
            self.contact_agg = cagg
            s.static("agglomerate_kind", ("agglomerate",), np.array(b.kinds, dtype=object), "1", "agglomerate type")
            s.static("sphere_agglomerate", ("sphere",), b.agg, "1", "agglomerate of each primary sphere")
            s.static("contact_agglomerate", ("contact",), cagg, "1", "agglomerate of each contact point")
            s.static("contact_spheres", ("contact", "pair"), csph, "1",
                     "spheres i, j of each contact (force of j on i; normal from i to j)")
            s.coord("quat", ["w", "x", "y", "z"], "1", "unit quaternion component")
            A, S, C = ("time", "agglomerate", "vec"), ("time", "sphere", "vec"), ("time", "contact")
            s.declare("Fn_star", C, "1", "normal contact force F_n / (mu gamma a^2), tensile positive")
            s.declare("contact_force_star", C + ("vec",), "1", "contact force (of sphere j on i) / (mu gamma a^2)")
            s.declare("contact_torque_star", C + ("vec",), "1", "contact torque / (mu gamma a^3)")
            s.declare("agglomerate_position", A, "lattice units", "agglomerate centre of mass")
            s.declare("agglomerate_velocity", A, "lattice units", "agglomerate velocity")
            s.declare("agglomerate_angular_velocity", A, "1/(lattice time)", "agglomerate angular velocity")
            s.declare("agglomerate_orientation", ("time", "agglomerate", "quat"), "1", "orientation quaternion (body to world)")
            s.declare("sphere_hydrodynamic_force", S, "lattice units", "hydrodynamic force on each primary sphere")
            s.declare("sphere_hydrodynamic_torque", S, "lattice units", "hydrodynamic torque on each primary sphere about its centre")
            s.declare("kinetic_energy_solids", t, "lattice units", "kinetic energy of all agglomerates")
            s.declare("collisions", t, "1", "contact events (soft-sphere springs engaging) since the start")
            s.declare("active_collisions", t, "1", "soft-sphere contacts engaged at the sample")
            s.declare("max_overlap_over_a", t, "1", "largest sphere overlap / a since the previous sample")
            s.declare("contact_residual", t, "1", "largest residual of the per-contact split / (mu gamma a^2)")
            # statistics, collected after the spin-up only: histogram of F_n* over all contacts
            s.coord("Fn_star_bin", 0.5 * (FN_EDGES[1:] + FN_EDGES[:-1]), "1", "centre of the F_n* histogram bin")
            s.static("Fn_star_bin_edges", ("Fn_star_edge",), FN_EDGES, "1", "edges of the F_n* histogram bins")
            self.fn_counts = np.zeros(FN_EDGES.size - 1, dtype=np.int64)
        for name in self.scene.extras:
            long = {"drag_force": ("lattice units", "hydrodynamic force on the sphere along the flow"),
                    "superficial_velocity": ("lattice units", "mean velocity over all nodes (volume flux per area)"),
                    "K": ("1", "drag over Stokes drag F / (6 pi mu a U)")}[name]
            s.declare(name, t, *long)
        s.declare("snapshot_t_star", ("snapshot",), "1", "time of the snapshot (t gamma)")
        s.declare("snapshot_velocity", ("snapshot", "vec", "z", "x"), "lattice units", "fluid velocity on the centre plane y = ny/2")
        s.declare("snapshot_deformation_rate", ("snapshot", "z", "x"), "1/(lattice time)",
                  "deformation rate (2 d_ij d_ij)^(1/2) on the centre plane y = ny/2")
        s.declare("snapshot_sphere_position", ("snapshot", "sphere", "vec"), "lattice units", "sphere centres at the snapshot")
        geo = self.geometry
        s.coord("z", np.arange(geo.nz) + 0.5, "lattice units", "wall-normal position")
        s.coord("x", np.arange(geo.nx) + 0.5, "lattice units", "streamwise position")
        return s

    def attrs(self, status):
        a = {f"case.{k}": v for k, v in output.flatten(self.case).items()}
        a.update(self.scene.attrs)
        a.update(
            scene=self.scene.name, steps_per_shear_time=self.T, spinup_end_t_star=self.n_spinup / self.T,
            force_unit=self.scene.force_unit, fluid_nodes=self.geometry.fluid_count, code_version=__version__,
            wall_time_s=self.wall_s, mlups=self.mlups, status=status,
            units_note="all dimensional values in lattice units")
        if self.susp is not None:
            a["particle_sub_steps"] = self.susp.sub_steps_taken
        return a

    @property
    def mlups(self):
        steps = self.fluid.time - self._t_start
        return steps * self.geometry.fluid_count / self.wall_s / 1e6 if self.wall_s > 0 else 0.0

    # -- state, checkpoints and files --------------------------------------------------------
    def initialise(self):
        init = self.scene.initial_velocity
        if init is not None:
            u = init(self.fluid)
            self.fluid.initialise(np.ones(u.shape[1]), u)

    def save_checkpoint(self):
        tmp = f"{self.ckpt}.tmp.npz"
        arrays = {f"series__{k}": v for k, v in self.series.state().items()}
        if self.susp is not None:
            arrays.update({f"susp__{k}": v for k, v in self.susp.get_state().items()})
            arrays["fn_counts"] = self.fn_counts
        np.savez(tmp, f=self.fluid.f, parity=self.fluid.parity, time=self.fluid.time,
                 wall_s=self.wall_s, case_hash=_case_hash(self.case), **arrays)
        os.replace(tmp, self.ckpt)

    def load_checkpoint(self):
        with np.load(self.ckpt, allow_pickle=False) as z:
            if str(z["case_hash"]) != _case_hash(self.case):
                raise SimulationError(f"checkpoint {self.ckpt} belongs to a different case; remove it or run without --resume")
            self.fluid.f[:] = z["f"]
            self.fluid.parity = int(z["parity"])
            self.fluid.time = int(z["time"])
            self.fluid._prepared = False
            self.wall_s = float(z["wall_s"])
            self.series.restore({k[8:]: z[k] for k in z.files if k.startswith("series__")})
            if self.susp is not None:
                self.susp.set_state({k[6:]: z[k] for k in z.files if k.startswith("susp__")})
                self.fn_counts[:] = z["fn_counts"]
        log.info("resumed from %s at step %d", self.ckpt, self.fluid.time)

    def write(self, status):
        if self.susp is not None:
            self.series.static("Fn_star_counts", ("Fn_star_bin",), self.fn_counts, "1",
                               "samples of F_n* per bin over all contacts, after the spin-up")
        output.write(self.out, self.series, self.attrs(status))

    # -- sampling -----------------------------------------------------------------------------
    def sample(self):
        fl = self.fluid
        s = diagnostics.summary(fl)
        t_star = fl.time / self.T
        if not (math.isfinite(s.mass) and math.isfinite(s.u_max)):
            raise SimulationError(f"non-finite flow field at step {fl.time} (t* = {t_star:.3f}), first seen near "
                                  f"node (x, y, z) = {s.where_max}")
        if s.mach_max > self.scene.mach_cap:
            raise SimulationError(f"peak Mach number {s.mach_max:.4f} exceeds the cap {self.scene.mach_cap:g} at step "
                                  f"{fl.time} (t* = {t_star:.3f}) at node (x, y, z) = {s.where_max}")
        row = dict(t_star=t_star, step=fl.time, u_bulk=s.u_bulk, u_max=s.u_max, mach_max=s.mach_max,
                   mass=s.mass, wall_force=diagnostics.wall_force(fl))
        if self.susp is not None:
            row.update(self._sample_particles())
        if self.scene.extras:
            row.update(self._sample_box(s))
        self.series.append(**row)
        return s

    def _sample_particles(self):
        sp = self.susp
        b = sp.bodies
        fu = self.scene.force_unit
        _, _, per_kind = sp.contact_loads()
        nc = self.contact_agg.size
        Fn, Fv, Tv = suspension.gather_contacts(b, per_kind, nc)
        resid = max((float(cl.residual.max()) for _, cl in per_kind.values() if cl.residual.size), default=0.0)
        row = dict(
            Fn_star=(Fn / fu).astype(np.float32), contact_force_star=(Fv / fu).astype(np.float32),
            contact_torque_star=(Tv / (fu * b.a)).astype(np.float32), agglomerate_position=b.x.copy(),
            agglomerate_velocity=b.v.copy(), agglomerate_angular_velocity=b.omega.copy(),
            agglomerate_orientation=b.q.copy(), sphere_hydrodynamic_force=sp.Fh.astype(np.float32),
            sphere_hydrodynamic_torque=sp.Th.astype(np.float32),
            kinetic_energy_solids=float(b.kinetic_energy().sum()), collisions=sp.collisions,
            active_collisions=sp.active_contacts, max_overlap_over_a=sp.max_overlap, contact_residual=resid / fu)
        sp.max_overlap = 0.0
        if self.fluid.time > self.n_spinup:
            self.fn_counts += np.histogram(np.clip(Fn / fu, FN_EDGES[0], FN_EDGES[-1]), FN_EDGES)[0]
        return row

    def _sample_box(self, s):
        sp = self.susp
        g = self.fluid.body_force[0]
        n = self.geometry.fluid_count
        Fd = float(sp.Fh[0, 0])
        # Guo velocity with the body force and the spheres' last forcing (the fluid gets -F_ibm)
        U = s.u_bulk - 0.5 * g + 0.5 * (g * n - float(sp.ibm.F_ibm[0, 0]) if sp.ibm.F_ibm is not None else g * n) / n
        a = self.scene.a
        return dict(drag_force=Fd, superficial_velocity=U, K=Fd / (6 * math.pi * self.scene.nu * a * U) if U else 0.0)

    def snapshot(self):
        U, G = diagnostics.plane_fields(self.fluid, self.geometry.ny // 2)
        r = self.susp.bodies.r.copy() if self.susp is not None else np.zeros((0, 3))
        self.series.append(snapshot_t_star=self.fluid.time / self.T, snapshot_velocity=U,
                           snapshot_deformation_rate=G, snapshot_sphere_position=r)

    # -- the loop -----------------------------------------------------------------------------
    def advance(self):
        if self.susp is not None:
            try:
                self.susp.step()
            except suspension.LostParticle as err:
                raise SimulationError(f"lost particle at step {self.fluid.time} (t* = {self.fluid.time / self.T:.3f}): {err}") from None
        else:
            self.fluid.step()

    def run(self, resume=False, checkpoint_s=None, stop_after_steps=None):
        checkpoint_s = checkpoint_s or self.case["checkpoint"]["wall_interval"]
        if resume and os.path.exists(self.ckpt):
            self.load_checkpoint()
        else:
            self.initialise()
        log.info("case: %s (scene %s)\nlattice parameters:\n%s", self.out, self.scene.name, self.scene.table)
        fl = self.fluid
        self._t_start = fl.time
        wall0 = self.wall_s
        t0 = time.perf_counter()
        last_ckpt = t0
        prog = Progress(self.n_total, fl.time)
        status = "complete"
        try:
            if fl.time == 0:
                self.sample()
                if 0 in self.snap_steps:
                    self.snapshot()
            while fl.time < self.n_total:
                self.advance()
                if fl.time in self.snap_steps:
                    self.snapshot()
                if fl.time % self.sample_every == 0:
                    mach = self.sample().mach_max
                    self.wall_s = wall0 + time.perf_counter() - t0
                    prog.update(fl.time, fl.time / self.T, self.mlups, mach)
                    if time.perf_counter() - last_ckpt > checkpoint_s:
                        self.save_checkpoint()
                        self.write("running")
                        last_ckpt = time.perf_counter()
                if stop_after_steps is not None and fl.time - self._t_start >= stop_after_steps:
                    status = "interrupted"
                    break
        except SimulationError as err:
            self.wall_s = wall0 + time.perf_counter() - t0
            self.write(f"failed: {err}")
            raise
        finally:
            prog.close()
        self.wall_s = wall0 + time.perf_counter() - t0
        self.save_checkpoint()
        self.write(status)
        return status


def run_case(case, out, resume=False):
    """Run a validated case and write ``out`` (netCDF)."""
    if case["scene"] == "granular_box":
        from .scenes import granular

        return granular.run_case(case, out)
    return CaseRun(case, out).run(resume=resume)
