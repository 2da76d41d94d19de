"""Resolved agglomerates in simple shear (scene ``couette``) against creeping-flow results (physics
sheet 4c): a free sphere and a tetrahedron spin at gamma/2; a touching doublet follows Jeffery's
orbit with Bretherton constant B = 0.592 (half-turn period 7.80/gamma) and carries the normal
force F_n* = 19.2 sin(2 phi)."""
import os
import tempfile

import numpy as np
import xarray as xr

from ..case import settings as settings_mod
from ..run import loop as run_mod
from ..particles import rigid

B_REF, FN_REF, HALF_PERIOD = 0.592, 19.2, 7.80


def shear_run(kind, a, T, duration, axis=(1.0, 0.0, 0.0), box=12.0, every=0.05, precision="float64",
              n_iter=None, out_dir=None, inner="lattice"):
    """One agglomerate ``kind`` of sphere radius ``a`` at the centre of a Couette cell of side
    ``box * a`` (``T`` steps per 1/gamma), its axis along ``axis``, for ``duration``/gamma, through
    ``solver.case.schema`` and ``solver.run.loop`` (``inner``: ``ibm.inner``); returns the output
    dataset (loaded) and the run's wall seconds."""
    spec = {"scene": "couette", "agglomerate": kind, "resolution": {"a": a, "steps_per_shear_time": T},
            "box_over_a": [box, box, box], "initial_axis": list(axis), "time": {"spinup": 0.0, "stats": duration},
            "sampling": {"every": every}, "precision": precision}
    spec["ibm"] = {"inner": inner}
    if n_iter is not None:
        spec["ibm"]["n_iter"] = int(n_iter)
    case = settings_mod.from_case(spec)
    out = os.path.join(out_dir or tempfile.mkdtemp(prefix="shear_"), f"{kind}_a{a:g}.nc")
    cr = run_mod.CaseRun(case, out)
    cr.run()
    with xr.open_dataset(out) as ds:
        return ds.load(), float(cr.wall_s)


def spin_rate(ds, t_min=0.5):
    """omega_y / gamma: rotation about the vorticity axis +y of u = gamma (z - H/2) x (so d phi/dt = -omega_y)."""
    sel = ds.t_star > t_min
    return ds.agglomerate_angular_velocity.sel(vec="y")[sel, 0].values * ds.attrs["steps_per_shear_time"]


def doublet_analysis(ds, t_min=0.5):
    """(B, C, half-turn period, peak |F_n*|) of a doublet run: Bretherton's constant from a least
    squares fit of the spin to (1 - B cos 2 phi)/2, the amplitude C of F_n* = C sin 2 phi, the time
    for phi to fall by pi (NaN if it did not) and the largest |F_n*|, all after ``t_min``."""
    q = ds.agglomerate_orientation[:, 0].values
    p = rigid.quat_to_matrix(q) @ rigid.BODY_AXIS
    phi = np.unwrap(np.arctan2(p[:, 2], p[:, 0]))
    t = ds.t_star.values
    sel = t > t_min
    w = spin_rate(ds, t_min)  # = -dphi/dt / gamma
    c2 = np.cos(2 * phi[sel])
    B = -np.polyfit(c2, 2 * w, 1)[0]
    Fn = ds.Fn_star[:, 0].values[sel]
    s2 = np.sin(2 * phi[sel])
    C = float(np.dot(Fn, s2) / np.dot(s2, s2))
    k = np.flatnonzero(phi <= phi[sel][0] - np.pi)
    t_half = float(t[k[0]] - t[sel][0]) if k.size else np.nan
    return float(B), C, t_half, float(np.abs(Fn).max())
