"""The time loop of one case: setup, stepping, sampling, checkpoints, progress and failure."""
import hashlib
import json
import logging
import math
import os
import sys
import time

import numpy as np

from . import __version__, case as case_mod, collision, diagnostics, fluid as fluid_mod, geometry, lattice
from . import output, units as units_mod

log = logging.getLogger("solver")


class SimulationError(RuntimeError):
    """The run went unstable or lost track of its state."""


def _case_hash(case):
    return hashlib.sha256(json.dumps(case, sort_keys=True).encode()).hexdigest()[:16]


def duct_profile(H, f0, mu, nterms=41):
    """Analytic velocity of laminar flow in a square duct of side H (Fourier series), on the
    node centres (j + 0.5, k + 0.5): array (H, H) indexed [z, y]."""
    s = np.arange(H) + 0.5
    y, z = s[None, :], s[:, None]
    u = np.zeros((H, H))
    for n in range(1, 2 * nterms, 2):
        u += (1.0 - np.cosh(n * np.pi * (z - H / 2) / H) / np.cosh(n * np.pi / 2)) * np.sin(n * np.pi * y / H) / n ** 3
    return 4.0 * f0 * H ** 2 / (np.pi ** 3 * mu) * u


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


class ChannelRun:
    """One channel case: the fluid, its samples and its checkpoints."""

    def __init__(self, case, out, threads=None):
        self.case = case
        self.out = out
        self.ckpt = f"{out}.ckpt.npz"
        self.units = case_mod.derive_units(case)
        u = self.units
        self.geometry = geometry.channel(u)
        rates = collision.rates(u.nu, case["collision"]["model"], case["collision"]["magic"])
        self.fluid = fluid_mod.Fluid(self.geometry, rates, (u.f0, 0.0, 0.0), np.dtype(case["precision"]))
        T = u.steps_per_shear_time
        self.T = T
        self.n_spinup = int(round(case["time"]["spinup"] * T))
        self.n_total = self.n_spinup + int(round(case["time"]["stats"] * T))
        self.sample_every = max(1, int(round(case["sampling"]["every"] * T)))
        self.snap_steps = sorted({int(round(t * T)) for t in case["sampling"]["snapshots"]})
        self.series = self._declare()
        self.snaps = self._declare_snapshots()
        self.wall_s = 0.0

    # -- output layout ------------------------------------------------------------------------
    def _declare(self):
        s = output.Series()
        s.declare("t_star", ("time",), "1", "time in units of 1/gamma_w (t gamma_w)")
        s.declare("step", ("time",), "1", "lattice time step")
        s.declare("u_bulk", ("time",), "lattice units", "mean streamwise velocity over the fluid volume")
        s.declare("u_max", ("time",), "lattice units", "peak fluid speed")
        s.declare("mach_max", ("time",), "1", "peak Mach number |u| sqrt(3)")
        s.declare("mass", ("time",), "lattice units", "total fluid mass")
        s.declare("wall_force", ("time", "vec"), "lattice units", "force of the fluid on the walls (momentum exchange)")
        s.coord("vec", ["x", "y", "z"], "1", "Cartesian component")
        return s

    def _declare_snapshots(self):
        s = output.Series()
        u = self.units
        s.meta.clear()
        s.declare("snapshot_t_star", ("snapshot",), "1", "time of the snapshot (t gamma_w)")
        s.declare("snapshot_velocity", ("snapshot", "vec", "z", "x"), "lattice units", "fluid velocity on the centre plane y = H/2")
        s.declare("snapshot_deformation_rate", ("snapshot", "z", "x"), "1/(lattice time)",
                  "deformation rate (2 d_ij d_ij)^(1/2) on the centre plane y = H/2")
        s.coord("z", np.arange(u.H) + 0.5, "lattice units", "wall-normal position")
        s.coord("x", np.arange(u.L) + 0.5, "lattice units", "streamwise position")
        return s

    def attrs(self, status):
        u = self.units
        a = {f"case.{k}": v for k, v in output.flatten(self.case).items()}
        a.update({k: v for k, v in u.as_dict().items()})
        a.update(
            steps_per_shear_time=self.T, spinup_end_t_star=self.n_spinup / self.T,
            fluid_nodes=self.geometry.fluid_count, code_version=__version__, wall_time_s=self.wall_s,
            mlups=self.mlups, status=status, units_note="all dimensional values in lattice units",
        )
        return a

    @property
    def mlups(self):
        steps = self.fluid.time - getattr(self, "_t_start", 0)
        return steps * self.geometry.fluid_count / self.wall_s / 1e6 if self.wall_s > 0 else 0.0

    # -- initial state and checkpoints --------------------------------------------------------
    def initialise(self):
        if self.case["initial_flow"] == "developed":
            # the analytic square-duct profile (exact for the uniform channel; a start closer to
            # the developed flow than rest for a contracted one, zero over the ridge)
            u = self.units
            prof = np.broadcast_to(duct_profile(u.H, u.f0, u.mu)[:, :, None], (u.H, u.H, u.L))
            ux = prof[self.geometry.fluid_mask]
            n = ux.size
            self.fluid.initialise(np.ones(n), np.stack([ux, np.zeros(n), np.zeros(n)]))

    def save_checkpoint(self):
        tmp = f"{self.ckpt}.tmp.npz"
        arrays = {f"series__{k}": v for k, v in self.series.state().items()}
        arrays.update({f"snap__{k}": v for k, v in self.snaps.state().items()})
        np.savez(tmp, f=self.fluid.f, parity=self.fluid.parity, time=self.fluid.time,
                 wall_s=self.wall_s, case_hash=_case_hash(self.case), **arrays)
        os.replace(tmp, self.ckpt)

    def load_checkpoint(self):
        with np.load(self.ckpt) as z:
            if str(z["case_hash"]) != _case_hash(self.case):
                raise SimulationError(f"checkpoint {self.ckpt} belongs to a different case; remove it or run without --resume")
            self.fluid.f[:] = z["f"]
            self.fluid.parity = int(z["parity"])
            self.fluid.time = int(z["time"])
            self.wall_s = float(z["wall_s"])
            self.series.restore({k[8:]: z[k] for k in z.files if k.startswith("series__")})
            self.snaps.restore({k[6:]: z[k] for k in z.files if k.startswith("snap__")})
        log.info("resumed from %s at step %d", self.ckpt, self.fluid.time)

    def write(self, status):
        ds_attrs = self.attrs(status)
        merged = output.Series()
        for s in (self.series, self.snaps):
            merged.meta.update(s.meta)
            merged.data.update(s.data)
            merged.coords.update(s.coords)
        output.write(self.out, merged, ds_attrs)

    # -- sampling -----------------------------------------------------------------------------
    def sample(self):
        fl = self.fluid
        s = diagnostics.summary(fl)
        t_star = fl.time / self.T
        if not (math.isfinite(s.mass) and math.isfinite(s.u_max)):
            raise SimulationError(f"non-finite flow field at step {fl.time} (t* = {t_star:.3f}), first seen near node (x, y, z) = {s.where_max}")
        if s.mach_max > self.units.mach_cap:
            raise SimulationError(f"peak Mach number {s.mach_max:.4f} exceeds the cap {self.units.mach_cap:g} at step {fl.time} "
                                  f"(t* = {t_star:.3f}) at node (x, y, z) = {s.where_max}")
        self.series.append(t_star=t_star, step=fl.time, u_bulk=s.u_bulk, u_max=s.u_max, mach_max=s.mach_max,
                           mass=s.mass, wall_force=diagnostics.wall_force(fl))
        return s

    def snapshot(self):
        U, G = diagnostics.plane_fields(self.fluid, self.units.H // 2)
        self.snaps.append(snapshot_t_star=self.fluid.time / self.T, snapshot_velocity=U, snapshot_deformation_rate=G)

    # -- the loop -----------------------------------------------------------------------------
    def run(self, resume=False, checkpoint_s=None, stop_after_steps=None):
        checkpoint_s = checkpoint_s or self.case["checkpoint"]["wall_interval"]
        if resume and os.path.exists(self.ckpt):
            self.load_checkpoint()
        else:
            self.initialise()
        log.info("case: %s\nlattice parameters:\n%s", self.out, self.units.table())
        fl = self.fluid
        self._t_start = fl.time
        wall0 = self.wall_s
        t0 = time.perf_counter()
        last_ckpt = t0
        prog = Progress(self.n_total, fl.time)
        status = "complete"
        mach = 0.0
        try:
            if fl.time == 0:
                mach = self.sample().mach_max
            while fl.time < self.n_total:
                fl.step()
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
            prog.close()
            raise
        finally:
            prog.close()
        self.wall_s = wall0 + time.perf_counter() - t0
        self.save_checkpoint()
        self.write(status)
        return status


def run_case(case, out, resume=False, threads=None):
    """Run a validated case and write ``out`` (netCDF)."""
    case_mod.check_scene(case)
    return ChannelRun(case, out, threads).run(resume=resume)
