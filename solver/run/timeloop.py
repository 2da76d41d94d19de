"""The one time loop of every scene: stepping, sampling, snapshots, checkpoints, progress and failure.

:class:`TimeLoop` drives a scene's physics through a few hooks that the scene's run supplies
(``solver/run/loop.py``: the scenes with a fluid; ``solver/run/dry.py``: the dry granular box):

* ``steps`` (steps done), ``n_total``, ``T`` (steps per 1/gamma_w), ``sample_every`` (steps),
  ``snap_steps``;
* ``initialise()``, ``advance()`` (one step; raises :class:`SimulationError` when the run goes
  unstable), ``sample()`` (one record along ``time``; returns the peak Mach number or None),
  ``snapshot()``, ``finish()`` (the checks of a complete run between samples);
* ``layout()`` (the file's ``netcdf.Layout``), ``attrs(status)``, ``flush_variables(writer)``
  (what is rewritten at every flush), ``get_state()``/``set_state(state)`` (arrays of a checkpoint),
  ``rate`` (MLUPS, or None) and ``header()`` (printed at the start).

The loop writes one netCDF file (``solver/io/netcdf.py``), appending records as they come, syncing
it with each checkpoint (a wall-clock interval); a finished run removes its checkpoint unless
``checkpoint.keep``. A run that fails writes what it has, marks the file ``failed: <reason>`` and
raises; an interrupted one (``stop_after_steps``, or SIGTERM / SIGINT, which end it after the
current step) keeps a checkpoint to resume from.
"""
import hashlib
import json
import logging
import os
import signal
import sys
import threading
import time
import zipfile

import numpy as np

from ..io import netcdf

log = logging.getLogger("solver")


class SimulationError(RuntimeError):
    """The run went unstable or lost track of its state."""


def case_hash(settings):
    """A digest of the validated case (the checkpoint belongs to it), without ``backend``: a
    checkpoint of either backend resumes on the other."""
    case = {k: v for k, v in settings.case.items() if k != "backend"}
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
        extra = "" if mlups is None else f"  MLUPS {mlups:.1f}"
        extra += "" if mach is None else f"  peak Mach {mach:.4f}"
        if self.bar is not None:
            self.bar.n = step
            self.bar.set_postfix_str(f"t*={t_star:.2f}{extra}", refresh=True)
        elif now - self.last >= self.every_s or step == self.total:
            self.last = now
            log.info("step %d/%d  t*=%.3f  ETA %.0f s%s", step, self.total, t_star, eta, extra)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class TimeLoop:
    """The loop over the steps of one case, writing ``out`` (netCDF) and ``out.ckpt.npz``.
    ``checkpoint``: the case's ``settings.Checkpoint`` (wall-clock interval, keep when complete);
    ``key``: what the checkpoint belongs to (:func:`case_hash`), checked on resume."""

    def __init__(self, out, checkpoint, key):
        self.checkpoint = checkpoint
        self.key = key
        self.out = out
        self.ckpt = f"{out}.ckpt.npz"
        self.wall_s = 0.0
        self._t_start = 0
        self.writer = None

    # -- checkpoints and files -----------------------------------------------------------------
    def save_checkpoint(self):
        self.flush("running")
        tmp = f"{self.ckpt}.tmp.npz"
        arrays = {f"count__{k}": np.array(v) for k, v in self.writer.counts.items()}
        np.savez(tmp, **self.get_state(), wall_s=self.wall_s, case_hash=self.key, **arrays)
        os.replace(tmp, self.ckpt)

    def load_checkpoint(self):
        """Restore the state of the checkpoint; returns the record counts of the output file. A
        checkpoint that cannot be read (truncated, corrupt, missing arrays) raises
        SimulationError naming the file and what to do; nothing is written before it is read."""
        try:
            with np.load(self.ckpt, allow_pickle=False) as z:
                state = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
            raise SimulationError(
                f"checkpoint {self.ckpt} cannot be read ({type(err).__name__}: {err}); restore it from a copy, "
                f"or remove it to start the case over (the output {self.out} is left as it was)") from None
        if str(state.get("case_hash")) != self.key:
            raise SimulationError(f"checkpoint {self.ckpt} belongs to a different case; remove it or run without --resume")
        try:
            counts = {k[7:]: int(v) for k, v in state.items() if k.startswith("count__")}
            self.set_state(state)
            self.wall_s = float(state["wall_s"])
        except (KeyError, ValueError) as err:
            raise SimulationError(
                f"checkpoint {self.ckpt} is incomplete ({type(err).__name__}: {err}); restore it from a copy, "
                f"or remove it to start the case over (the output {self.out} is left as it was)") from None
        log.info("resumed from %s at step %d", self.ckpt, self.steps)
        return counts

    def open_output(self, counts=None):
        if counts is not None and not os.path.exists(self.out):
            raise SimulationError(f"checkpoint {self.ckpt} found but its output {self.out} is missing; "
                                  f"remove the checkpoint to start again")
        self.writer = netcdf.Writer(self.out, self.layout(), self.attrs("running"), counts=counts)

    def flush(self, status):
        """What is rewritten at every flush (running statistics, buffered records) and the
        attributes into the file; sync."""
        self.flush_variables(self.writer)
        self.writer.set_attrs(self.attrs(status))
        self.writer.sync()

    #: the signals that stop a run at the end of the current step with a checkpoint: a
    #: scheduler's notice before its time limit (SLURM sends SIGTERM), Snakemake stopping its
    #: jobs, Ctrl-C
    STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def _catch_signals(self):
        """Handlers that note a stop signal (``stop_signal``) for the loop to act on; the old
        handlers, to restore (none outside the main thread, where signals cannot be caught)."""
        self.stop_signal = None

        def note(signum, frame):
            self.stop_signal = signum

        if threading.current_thread() is not threading.main_thread():
            return {}
        return {s: signal.signal(s, note) for s in self.STOP_SIGNALS}

    # -- the loop -----------------------------------------------------------------------------
    def run(self, resume=False, checkpoint_s=None, stop_after_steps=None):
        """Run (or, with ``resume`` and a checkpoint, continue) the case; returns the status
        (``complete``, ``interrupted`` after ``stop_after_steps``, or ``interrupted by SIGTERM``
        / ``SIGINT``: a stop signal ends the run after the current step, with a checkpoint that
        ``resume`` continues from, the output file closed and readable)."""
        old_handlers = self._catch_signals()
        try:
            return self._run(resume, checkpoint_s, stop_after_steps)
        finally:
            for s, h in old_handlers.items():
                signal.signal(s, h)

    def _run(self, resume, checkpoint_s, stop_after_steps):
        checkpoint_s = checkpoint_s or self.checkpoint.wall_interval
        if resume and os.path.exists(self.ckpt):
            self.open_output(self.load_checkpoint())
        else:
            self.initialise()
            self.open_output()
        log.info("%s", self.header())
        self._t_start = self.steps
        wall0 = self.wall_s
        t0 = time.perf_counter()
        last_ckpt = t0
        prog = Progress(self.n_total, self.steps)
        status = "complete"
        try:
            if self.steps == 0:
                self.sample()
                if 0 in self.snap_steps:
                    self.snapshot()
            while self.steps < self.n_total:
                self.advance()
                if self.steps in self.snap_steps:
                    self.snapshot()
                if self.steps % self.sample_every == 0:
                    mach = self.sample()
                    self.wall_s = wall0 + time.perf_counter() - t0
                    prog.update(self.steps, self.steps / self.T, self.rate, mach)
                    if time.perf_counter() - last_ckpt > checkpoint_s:
                        self.save_checkpoint()
                        last_ckpt = time.perf_counter()
                if stop_after_steps is not None and self.steps - self._t_start >= stop_after_steps:
                    status = "interrupted"
                    break
                if self.stop_signal is not None:
                    status = f"interrupted by {signal.Signals(self.stop_signal).name}"
                    log.info("%s at step %d: writing a checkpoint", status, self.steps)
                    break
            if status == "complete":
                self.finish()
        except SimulationError as err:
            self.wall_s = wall0 + time.perf_counter() - t0
            self.flush(f"failed: {err}")
            self.writer.close()
            raise
        finally:
            prog.close()
        self.wall_s = wall0 + time.perf_counter() - t0
        if status == "complete" and not self.checkpoint.keep:
            self.flush(status)
            self.writer.close()
            if os.path.exists(self.ckpt):
                os.remove(self.ckpt)
        else:
            self.save_checkpoint()
            self.flush(status)
            self.writer.close()
        return status
