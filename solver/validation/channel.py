"""A short particle-laden channel case: the pooled statistics of F_n* over every contact and
every step after the spin-up (mean, standard deviation, 1st and 99th percentiles), for comparing
settings against a reference run (and two seeds of the reference against each other, which is
what so short a window can resolve)."""
import math
import os
import tempfile

import xarray as xr

from ..case import settings as settings_mod
from ..run import loop as run_mod
from ..stats.contact_statistics import histogram_percentiles


def channel_stats(a=3.0, steps_per_shear_time=660, n_iter=3, precision="float32", prefactor="classical", seed=1,
                  agglomerate="quadruplet", phi=0.062, h_over_H=0.0, spinup=2.0, stats=6.0, mach_cap=0.2,
                  out_dir=None):
    """Run the case (developed flow) and return a dict: ``mean``, ``std``, ``p01``, ``p99`` of
    F_n*, ``samples`` (contacts x steps pooled), ``peak_mach``, ``wall_s``, ``steps``,
    ``fluid_nodes``."""
    raw = {"scene": "channel", "agglomerate": agglomerate, "phi": phi, "h_over_H": h_over_H,
           "resolution": {"a": a, "steps_per_shear_time": steps_per_shear_time}, "initial_flow": "developed",
           "time": {"spinup": spinup, "stats": stats}, "sampling": {"every": 0.5}, "precision": precision,
           "mach_cap": mach_cap, "seed": int(seed), "ibm": {"n_iter": int(n_iter)},
           "interactions": {"prefactor": prefactor}}
    case = settings_mod.from_case(raw)
    out = os.path.join(out_dir or tempfile.mkdtemp(prefix="channel_"), "run.nc")
    cr = run_mod.CaseRun(case, out)
    cr.run()
    st = cr.stats
    n, s, s2 = st.moments[0], st.moments[1], st.moments[2]
    mean = s / n
    p01, p99 = histogram_percentiles(st.edges, st.counts, [1, 99])
    p01, p99 = max(p01, st.moments[3]), min(p99, st.moments[4])  # within-bin interpolation stays inside the extremes
    with xr.open_dataset(out) as ds:
        peak_mach = float(ds["mach_max"].max())
    return dict(mean=float(mean), std=float(math.sqrt(max(s2 / n - mean * mean, 0.0))), p01=float(p01), p99=float(p99),
                samples=float(n), peak_mach=peak_mach,
                wall_s=float(cr.wall_s), steps=int(cr.fluid.time), fluid_nodes=int(cr.geometry.fluid_count))
