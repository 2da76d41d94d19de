"""What a case costs before it runs: nodes, steps, spheres, memory and a runtime estimate.

The one estimate, used by ``python -m solver units`` and, in-process, by the workflow's per-rule
resources (``workflow/rules/common.smk``). The memory estimate counts the arrays the solver
allocates (populations, force and moment fields, masks) with a margin for the interpreter and
numba; the runtime estimate uses per-thread throughputs measured on the project's reference
machine (``docs/performance*.md``): it is an order of magnitude for a scheduler, not a benchmark.
The agglomerate count is the one the run places (``packing.count_for_fraction`` over the fluid
nodes of the channel).
"""
import math

from ..lbm import geometry
from ..particles import packing
from ..particles import rigid

#: fluid node updates per second per thread (float32; float64 runs at about half)
FLUID_UPDATES_PER_THREAD_S = 35e6
#: immersed-boundary + interaction cost per sphere and step, in thread-seconds per a^2
SPHERE_STEP_THREAD_S_PER_A2 = 1.5e-5
#: resident memory besides the arrays (interpreter, numba, libraries), MB
BASE_MB = 350.0


def estimate(settings):
    """Cost of a channel case (``settings.Settings`` with its ``units``): a dict of nodes, steps,
    spheres, populations_mb, memory_mb and runtime_s_per_thread_estimate."""
    units = settings.units
    H, L, a = units.H, units.L, units.a
    nodes = H * H * L
    padded = (H + 2) * (H + 2) * (L + 2)
    steps = settings.time.steps(units.steps_per_shear_time)[1]
    item = 4 if settings.precision == "float32" else 8
    spheres = 0
    if settings.has_spheres and settings.phi > 0:
        n, _ = packing.count_for_fraction(settings.phi, settings.agglomerate, a, geometry.channel_fluid_count(units))
        spheres = rigid.NSPHERES[settings.agglomerate] * n
    pop_mb = 19 * padded * item / 1e6
    # populations, then per node: velocity moments and force (3 + 3 values), masks (2 bytes)
    fields_mb = padded * (6 * item + 2) / 1e6 if spheres else padded * 2 / 1e6
    markers_mb = spheres * 4 * math.pi * a * a * 64 * 8 / 1e6  # markers x (stencils, weights)
    memory_mb = BASE_MB + pop_mb + fields_mb + markers_mb
    thread_s = steps * (nodes / FLUID_UPDATES_PER_THREAD_S * (item / 4)
                        + spheres * SPHERE_STEP_THREAD_S_PER_A2 * a * a)
    return dict(nodes=nodes, steps=steps, spheres=spheres, populations_mb=round(pop_mb, 1),
                memory_mb=round(memory_mb), runtime_s_per_thread_estimate=round(thread_s))
