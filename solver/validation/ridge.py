"""Steady single-phase flow through the channel, uniform or with the ridge (a contraction), at a
given resolution: the force balance and the flow rate the resolution study compares against the
finest run."""
import numpy as np

from ..case import units
from ..lbm import collision, diagnostics, fluid, geometry
from ..scenes.flow import developed_velocity


def steady_channel(h_over_H, contraction="one-sided", a=1.2, T=400, dtype=np.float64, start="rest", tol=1e-7,
                   chunk=200, max_chunks=100):
    """The channel of ``units.channel_units`` (a, h_over_H, contraction, steps_per_shear_time=T) run
    to steady state: until the total wall force changes by less than ``tol`` of its streamwise
    value between checks ``chunk`` steps apart. ``start``: "rest", or "duct" (the developed
    empty-duct profile, which converges sooner). Returns ``(units, geometry, fluid, F, steps)``,
    F the total force (3,) of the walls and the ridge on the fluid."""
    u = units.channel_units(channel=units.Channel(h_over_H=h_over_H, contraction=contraction), resolution=units.Resolution(a=a, steps_per_shear_time=T))
    geo = geometry.channel(u)
    fl = fluid.Fluid(geo, collision.rates(u.nu), (u.f0, 0, 0), dtype)
    if start == "duct":
        U = developed_velocity(u, geo)
        fl.initialise(np.ones(U.shape[1]), U)
    prev = None
    steps = 0
    for _ in range(max_chunks):
        fl.run(chunk)
        steps += chunk
        F = diagnostics.wall_force(fl)
        if prev is not None and np.abs(F - prev).max() < tol * abs(F[0]):
            break
        prev = F
    return u, geo, fl, F, steps


def flow_rate(a, h_over_H, steps_per_shear_time, dtype=np.float64, tol=1e-7):
    """The steady bulk velocity of the channel (mean over the fluid volume) in units of the empty
    duct's, ``u_bulk / (0.035144 f0 H^2 / mu)``: 1 for the uniform channel, less with the ridge;
    resolution-independent in the continuum limit. Returns ``(ratio, steps, fluid nodes)``."""
    u, geo, fl, F, steps = steady_channel(h_over_H, a=a, T=steps_per_shear_time, dtype=dtype, start="duct",
                                          tol=tol)
    ub = diagnostics.summary(fl).u_bulk
    return float(ub / (units.DUCT_UMEAN * u.f0 * u.H ** 2 / u.mu)), steps, int(geo.fluid_count)
