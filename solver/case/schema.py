"""Case files: the YAML schema (``solver/data/case.schema.yaml``), defaults and validation.

``validate`` returns a plain nested dict with every default filled in. Unknown keys, out-of-range
values and non-finite numbers (NaN, +-inf: one rule for every number of the schema, see
``_finite_type``) are rejected with a message naming the key and the allowed range, before any
compute starts. The cross-field checks that need the lattice parameters (resolution of the ridge,
Mach number, relaxation rates, radius calibration) are made where the typed settings are built
(``solver/case/settings.py``, the one reader of the validated dict).
"""
import copy
import functools
from importlib import resources
import math

import jsonschema
import yaml

from ..ibm.settings import RIGID_MIN_DENSITY_RATIO


class CaseError(ValueError):
    """A case file that cannot be run as written."""


@functools.lru_cache(maxsize=1)
def _schema_parsed():
    return yaml.safe_load(resources.files("solver").joinpath("data/case.schema.yaml").read_text())


def schema():
    """The case schema (JSON Schema, draft 2020-12) as a dict (a fresh copy: the validator puts
    the schema's default objects into the cases; the file is parsed once per process)."""
    return copy.deepcopy(_schema_parsed())


def _with_defaults(validator_class):
    """A validator that fills in ``default`` values of missing properties (jsonschema FAQ)."""
    validate_props = validator_class.VALIDATORS["properties"]

    def set_defaults(validator, properties, instance, sch):
        if isinstance(instance, dict):
            for name, sub in properties.items():
                if "default" in sub and name not in instance:
                    instance[name] = copy.deepcopy(sub["default"])
        yield from validate_props(validator, properties, instance, sch)

    return jsonschema.validators.extend(validator_class, {"properties": set_defaults})


def _finite_type(base_type):
    """The ``type`` keyword, plus: a number must be finite. NaN passes every ``minimum`` and
    ``maximum`` (each comparison with it is false) and infinity is no length or time, so both are
    refused wherever the schema allows a number; a property that means something by infinity
    says so with ``x-allow-infinity: true``."""
    def check(validator, types, instance, sch):
        yield from base_type(validator, types, instance, sch)
        if isinstance(instance, float) and not math.isfinite(instance):
            if not (math.isinf(instance) and sch.get("x-allow-infinity")):
                yield jsonschema.ValidationError(f"{instance!r} is not a finite number")
    return check


_Validator = jsonschema.validators.extend(
    _with_defaults(jsonschema.Draft202012Validator),
    {"type": _finite_type(jsonschema.Draft202012Validator.VALIDATORS["type"])})


def _allowed(sch):
    """The allowed range of a (sub)schema in words: bounds, enum, else type; for arrays, of their items."""
    bounds = []
    for k, sym in (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="), ("exclusiveMaximum", "<")):
        if k in sch:
            bounds.append(f"{sym} {sch[k]}")
    if "enum" in sch:
        bounds.append("one of " + " | ".join(map(str, sch["enum"])))
    if sch.get("type") == "array" and isinstance(sch.get("items"), dict):
        n = sch.get("minItems") if sch.get("minItems") == sch.get("maxItems") else None
        return f"{n or 'a list of'} numbers, each {_allowed(sch['items']) or 'any'}"
    if "type" in sch and not bounds:
        bounds.append(f"type {sch['type']}")
    return ", ".join(bounds)


def _describe(err):
    path = ".".join(str(p) for p in err.absolute_path) or "(top level)"
    sch = err.schema if isinstance(err.schema, dict) else {}
    if err.validator == "additionalProperties":
        allowed = ", ".join(sorted(sch.get("properties", {})))
        extra = sorted(set(err.instance) - set(sch.get("properties", {})))
        where = f"{path}." if err.absolute_path else ""
        return f"unknown key '{where}{extra[0]}'; allowed keys here: {allowed}"
    if err.validator == "oneOf":
        alternatives = " | ".join(_allowed(alt) or "?" for alt in sch["oneOf"])
        return f"{path} = {err.instance!r}: not one of the allowed forms (allowed: {alternatives})"
    bounds = _allowed(sch)
    allowed = f" (allowed: {bounds})" if bounds else ""
    return f"{path} = {err.instance!r}: {err.message}{allowed}"


def validate(raw):
    """Validate a case dict against the schema and the scene rules; return a copy with all
    defaults filled in (``settings.build`` makes the cross-field checks)."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise CaseError(f"a case file must hold a mapping of keys to values, not {type(raw).__name__}")
    case = copy.deepcopy(raw)
    errors = sorted(_Validator(schema()).iter_errors(case), key=lambda e: list(e.absolute_path))
    if errors:
        raise CaseError("invalid case: " + "; ".join(_describe(e) for e in errors))
    check_scene(case)
    return case


def load(path):
    """Read and validate a case YAML file."""
    try:
        with open(path) as fh:
            raw = yaml.safe_load(fh)
    except FileNotFoundError:
        raise CaseError(f"case file {path} does not exist") from None
    except yaml.YAMLError as err:
        raise CaseError(f"case file {path} is not valid YAML: {err}") from None
    return validate(raw)


SCENE_AGGLOMERATES = {
    "channel": ("none", "sphere", "doublet", "triplet", "quadruplet"),
    "couette": ("none", "sphere", "doublet", "triplet", "quadruplet"),
    "periodic_box": ("sphere",),
    "granular_box": ("none", "sphere"),
}


def check_scene(case):
    """Scene-level checks: which keys and combinations each scene takes."""
    scene = case["scene"]
    allowed = SCENE_AGGLOMERATES[scene]
    if case["agglomerate"] not in allowed:
        raise CaseError(f"agglomerate = {case['agglomerate']!r} is not available in scene {scene}; "
                        f"allowed: {' | '.join(allowed)}")
    box = case.get("box_over_a")
    if box is not None:
        if scene == "channel":
            raise CaseError("box_over_a is not used by scene channel (its size is set by L_over_H and a_over_H)")
        if scene == "periodic_box" and isinstance(box, list):
            raise CaseError(f"box_over_a = {box!r}: scene periodic_box is a cube; allowed: one number > 2")
        if scene in ("couette", "granular_box") and not isinstance(box, list):
            raise CaseError(f"box_over_a = {box!r}: scene {scene} needs [Lx, Ly, Lz] in units of a (each > 2)")
    finite = sorted(k for k, v in (case.get("bonds") or {}).items() if math.isfinite(v))
    if finite and (scene not in ("channel", "couette") or case["agglomerate"] in ("none", "sphere")):
        raise CaseError(f"bonds.{finite[0]} = {case['bonds'][finite[0]]!r}: bonds need agglomerates of two or more "
                        f"spheres in scene channel or couette (here scene {scene}, agglomerate "
                        f"{case['agglomerate']}); allowed: .inf, or leave bonds out")
    if case["ibm"]["inner"] == "rigid" and case["density_ratio"] < RIGID_MIN_DENSITY_RATIO:
        raise CaseError(f"ibm.inner = 'rigid' with density_ratio = {case['density_ratio']}: the rigid inner fluid needs "
                        f"density_ratio >= {RIGID_MIN_DENSITY_RATIO} (allowed range [{RIGID_MIN_DENSITY_RATIO}, inf)); "
                        "use ibm.inner: lattice below it")
    if scene == "channel" and case["agglomerate"] != "none" and case["phi"] <= 0:
        raise CaseError(f"phi = {case['phi']} with agglomerate {case['agglomerate']}: allowed range (0, 0.3]")
