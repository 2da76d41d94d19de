"""Steady laminar flow in a square duct against the analytic series (``solver.validation.analytic``)."""
import numpy as np

from .analytic import duct_profile
from ..lbm import collision, fluid, geometry, lattice


def duct_flow(H, nu, model="trt", dtype=np.float64, tol=1e-10, f0=None):
    """Steady flow through an x-invariant duct of H x H fluid nodes (2 nodes long, periodic in x,
    bounce-back walls), driven by the body force ``f0`` (default: a small one, Re ~ 1), started
    from the series and run until the bulk velocity changes by less than ``tol`` relatively.
    Returns ``(error, ux, u_series, f0, steps)``: the relative L2 error of u_x against the
    series on the nodes, the (H, H) fields and the steps run."""
    if f0 is None:
        f0 = 1e-6 * 24 ** 2 / H ** 2 * nu / 0.2
    geo = geometry.Geometry(2, H, H, (True, False, False))
    fl = fluid.Fluid(geo, collision.rates(nu, model), (f0, 0.0, 0.0), dtype)
    u_a = duct_profile(H, f0, nu)
    nodes = fl.fluid_nodes
    U = np.zeros((3, nodes.size))
    U[0] = np.repeat(u_a.ravel(), 2)
    fl.set_populations(nodes, lattice.equilibrium(np.ones(nodes.size), U))
    prev = None
    steps = 0
    chunk = int(0.02 * H * H / nu) + 2
    for _ in range(400):
        fl.run(chunk)
        steps += chunk
        _, u = fl.velocity_at(nodes)
        ub = u[0].mean()
        if prev is not None and abs(ub - prev) < tol * abs(ub):
            break
        prev = ub
    ux = u[0].reshape(H, H, 2)[:, :, 0]
    return float(np.linalg.norm(ux - u_a) / np.linalg.norm(u_a)), ux, u_a, f0, steps
