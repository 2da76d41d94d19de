"""The shipped hydrodynamic-radius table (``solver/ibm/data/hydrodynamic_radius.json``) and its
lookup: the IBM input radius that gives a wanted hydrodynamic radius at a viscosity.

This is all that case validation needs of the calibration: it reads a JSON file and
interpolates, and imports neither the fluid nor the immersed boundary. The Ladd runs that make
the table are in ``calibration.py`` (method in its docstring).

``input_radius(a_h, nu, settings)`` interpolates the offset ``a_h - a_input`` linearly in
log(nu) within each tabulated radius, then linearly in a between the two tabulated radii around
``a_h``; outside the table's range, or for forcing settings the table was not made with, it
raises ``CalibrationError``.
"""
import json
from pathlib import Path

import numpy as np

from .settings import ForcingSettings

TABLE_PATH = Path(__file__).with_name("data") / "hydrodynamic_radius.json"


class CalibrationError(ValueError):
    """A calibration request outside the table's range or settings."""


def load_table(path=None):
    """The calibration table (dict with 'settings', 'method' and 'entries') from ``path`` or the
    shipped ``solver/ibm/data/hydrodynamic_radius.json``."""
    p = TABLE_PATH if path is None else Path(path)
    with open(p) as fh:
        return json.load(fh)


def default_settings():
    """The forcing settings of ``ibm.IBM``'s defaults, as a dict."""
    return ForcingSettings().as_dict()


def _forcing(settings):
    """``ForcingSettings`` from None (the defaults), a ``ForcingSettings`` or a dict of some of
    its fields (a table's ``settings``, where ``n_iter`` may be null)."""
    if isinstance(settings, ForcingSettings):
        return settings
    given = {k: v for k, v in dict(settings or {}).items() if v is not None}
    return ForcingSettings(**given)


def settings_match(settings, table_settings):
    """Whether a table made with ``table_settings`` applies to an IBM with ``settings``. With warm
    start the calibrated steady state does not depend on n_iter, so n_iter is compared only
    without it."""
    s, t = _forcing(settings), _forcing(table_settings)
    same = (s.kernel == t.kernel and s.warm_start == t.warm_start and abs(s.retraction - t.retraction) < 1e-12)
    if same and not s.warm_start:
        same = s.n_iter == t.n_iter
    return same


def _offset_at_nu(rows, nu, a):
    """Offset a_h - a_input at nu, linear in log nu within one radius's rows."""
    nus = np.array([r["nu"] for r in rows])
    off = np.array([r["offset"] for r in rows])
    o = np.argsort(nus)
    nus, off = nus[o], off[o]
    # a viscosity derived from a rounded Mach number or step count may miss the table's end by
    # round-off (a = 3 at Mach 0.0464: nu = 0.806873 against 0.806885): accept it within 1e-4
    eps = 1e-4
    if nu < nus[0] * (1 - eps) or nu > nus[-1] * (1 + eps):
        raise CalibrationError(
            f"nu = {nu:.6g} is outside the calibrated range [{nus[0]:.6g}, {nus[-1]:.6g}] at a = {a:g}; "
            "extend the table with scripts/calibrate_radius.py --nu ...")
    if nus.size == 1:
        return float(off[0])
    return float(np.interp(np.log(nu), np.log(nus), off))


def input_radius(a_h, nu, settings=None, table=None):
    """Input radius that gives hydrodynamic radius ``a_h`` at viscosity ``nu`` for the forcing
    ``settings`` (``ForcingSettings``, or a dict of some of its fields; None: the defaults),
    interpolated from ``table`` (default: the shipped one). Raises ``CalibrationError`` outside
    the table's range or for settings the table was not made with."""
    tab = load_table() if table is None else table
    s = _forcing(settings)
    if not settings_match(s, tab["settings"]):
        raise CalibrationError(
            f"no calibration for IBM settings {s.as_dict()}; the table was made with {tab['settings']} "
            "(regenerate it with scripts/calibrate_radius.py)")
    rows = {}
    for e in tab["entries"]:
        rows.setdefault(float(e["a"]), []).append(e)
    radii = np.array(sorted(rows))
    eps = 1e-9
    if not (radii[0] - eps <= a_h <= radii[-1] + eps):
        raise CalibrationError(
            f"a_h = {a_h:g} is outside the calibrated range [{radii[0]:g}, {radii[-1]:g}] lattice units")
    k = int(np.searchsorted(radii, a_h - eps))
    if abs(radii[k] - a_h) <= eps:
        return float(a_h - _offset_at_nu(rows[radii[k]], nu, radii[k]))
    lo, hi = radii[k - 1], radii[k]
    o_lo = _offset_at_nu(rows[lo], nu, lo)
    o_hi = _offset_at_nu(rows[hi], nu, hi)
    t = (a_h - lo) / (hi - lo)
    return float(a_h - ((1 - t) * o_lo + t * o_hi))
