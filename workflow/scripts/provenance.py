"""Which settings and which code made each run: the resolved case each netCDF file stores
(attribute ``case_yaml``: every key of the case with the solver's defaults filled in) and the
commit (``code_commit``), and the check that runs put side by side differ only in the axes being
compared. Used by the table, results and breakage scripts; no physics here."""
import numpy as np
import yaml

#: keys never compared: how a run was checkpointed does not change its result
OPERATIONAL = ("checkpoint",)


class SettingsMismatch(ValueError):
    """Runs compared that differ in settings other than the compared axes."""


def resolved_case(ds, path):
    """The resolved case of a run (``case_yaml``); a file without it is refused, naming it."""
    text = ds.attrs.get("case_yaml")
    if not text:
        raise SettingsMismatch(f"{path}: no case_yaml attribute (a run of an old solver version): rerun it")
    return yaml.safe_load(str(text)) or {}


def flat(case, prefix=""):
    """A nested case as {dotted key: value} (lists as tuples)."""
    out = {}
    for k, v in (case or {}).items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flat(v, key + "."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def _under(key, prefixes):
    return any(key == p or key.startswith(p + ".") for p in prefixes)


def under(case, axis):
    """The values of a case under the key ``axis`` (``phi``, or a block such as ``resolution``), as
    a sorted tuple of (dotted key, value): what identifies a point along that axis."""
    return tuple(sorted((k, v) for k, v in flat(case).items() if _under(k, (axis,))))


def differing(a, b, allowed=(), ignore=OPERATIONAL):
    """Dotted keys whose values differ between the cases ``a`` and ``b`` (missing on one side
    counts), leaving out keys under ``allowed`` (the compared axes) and ``ignore``."""
    fa, fb = flat(a), flat(b)
    skip = tuple(allowed) + tuple(ignore)
    return sorted(k for k in set(fa) | set(fb) if not _under(k, skip) and not _same(fa.get(k), fb.get(k)))


def _same(x, y):
    if isinstance(x, float) and isinstance(y, float):
        return x == y or (np.isnan(x) and np.isnan(y))
    return x == y


def check_same(case_a, path_a, case_b, path_b, allowed=(), ignore=OPERATIONAL, what="compared"):
    """Raise :class:`SettingsMismatch` naming both files and the keys where the resolved cases
    differ outside ``allowed``."""
    keys = differing(case_a, case_b, allowed, ignore)
    if keys:
        fa, fb = flat(case_a), flat(case_b)
        shown = "; ".join(f"{k}: {fa.get(k)!r} against {fb.get(k)!r}" for k in keys[:6])
        more = f" (and {len(keys) - 6} more)" if len(keys) > 6 else ""
        raise SettingsMismatch(f"{path_a} and {path_b} are {what} but their resolved settings differ in more than "
                               f"{', '.join(allowed) or 'nothing'}: {shown}{more}")


def profile_of(cases, axes=("agglomerate", "phi", "h_over_H", "seed")):
    """The settings shared by every case of ``cases`` (a list of resolved cases), as {dotted key:
    value}, leaving out the axes and the operational keys; keys whose values differ between the
    cases map to the sorted set of their values."""
    flats = [flat(c) for c in cases]
    out = {}
    for k in sorted(set().union(*flats)) if flats else []:
        if _under(k, tuple(axes) + OPERATIONAL):
            continue
        vals = {repr(f.get(k)) for f in flats}
        out[k] = flats[0].get(k) if len(vals) == 1 else sorted(vals)
    return out
