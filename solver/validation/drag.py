"""Drag of a calibrated sphere held in a periodic cube (a simple-cubic array) against the series of
Sangani & Acrivos / Zick & Homsy (``solver.ibm.calibration``)."""
import math

import numpy as np

from ..ibm import calibration as cal
from ..ibm import radius_table
from ..ibm.settings import ForcingSettings


def sc_drag(a, nu=None, L_over_a=4.0, n_iter=3, dtype=np.float64, tol=3e-5):
    """The calibrated sphere of hydrodynamic radius ``a`` (production viscosity at that ``a``
    unless ``nu``) in a cube of side ``L_over_a * a``, run to steady state. Returns
    ``(K / K_SC - 1, result)`` with K = F / (6 pi mu a U) and ``result`` the ``LaddResult``."""
    nu = cal.nu_production(a) if nu is None else nu
    L = int(round(L_over_a * a))
    forcing = ForcingSettings(n_iter=n_iter)
    r = cal.ladd_run(radius_table.input_radius(a, nu, forcing), L, nu, forcing=forcing, dtype=dtype, tol=tol)
    K = r.F / (6.0 * math.pi * nu * a * r.U)
    return float(K / cal.drag_coefficient_sc(cal.solid_fraction(a, L)) - 1.0), r
