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


#: the case of :func:`channel_stats` (case keys; a call overrides any of them)
BASE = {"scene": "channel", "agglomerate": "quadruplet", "phi": 0.062, "h_over_H": 0.0,
        "resolution": {"a": 3.0, "steps_per_shear_time": 660}, "initial_flow": "developed",
        "time": {"spinup": 2.0, "stats": 6.0}, "sampling": {"every": 0.5}, "precision": "float32",
        "mach_cap": 0.2, "seed": 1, "ibm": {"n_iter": 3}, "interactions": {"prefactor": "classical"}}


def channel_stats(over=None, out_dir=None):
    """Run the case :data:`BASE` with the case keys ``over`` deep-merged in (developed flow) and
    return a dict: ``mean``, ``std``, ``p01``, ``p99`` of F_n*, ``samples`` (contacts x steps
    pooled), ``peak_mach``, ``wall_s``, ``steps``, ``fluid_nodes``."""
    case = settings_mod.from_case(settings_mod.deep_merge(BASE, over))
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
