"""Case files: the YAML schema (``solver/data/case.schema.yaml``), defaults and validation.

A case is a plain nested dict after validation, with every default filled in. Unknown keys and
out-of-range values are rejected with a message naming the key and the allowed range, before any
compute starts. Cross-field checks (resolution of the ridge, Mach number, relaxation rates) are
made by deriving the lattice parameters (``solver/units.py``).
"""
import copy
from importlib import resources

import jsonschema
import yaml

from . import units as units_mod


class CaseError(ValueError):
    """A case file that cannot be run as written."""


def schema():
    """The case schema (JSON Schema, draft 2020-12) as a dict."""
    text = resources.files("solver").joinpath("data/case.schema.yaml").read_text()
    return yaml.safe_load(text)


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


_Validator = _with_defaults(jsonschema.Draft202012Validator)


def _describe(err):
    path = ".".join(str(p) for p in err.absolute_path) or "(top level)"
    sch = err.schema if isinstance(err.schema, dict) else {}
    if err.validator == "additionalProperties":
        allowed = ", ".join(sorted(sch.get("properties", {})))
        extra = sorted(set(err.instance) - set(sch.get("properties", {})))
        where = f"{path}." if err.absolute_path else ""
        return f"unknown key '{where}{extra[0]}'; allowed keys here: {allowed}"
    bounds = []
    for k, sym in (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="), ("exclusiveMaximum", "<")):
        if k in sch:
            bounds.append(f"{sym} {sch[k]}")
    if "enum" in sch:
        bounds.append("one of " + " | ".join(map(str, sch["enum"])))
    if "type" in sch and not bounds:
        bounds.append(f"type {sch['type']}")
    allowed = f" (allowed: {', '.join(bounds)})" if bounds else ""
    return f"{path} = {err.instance!r}: {err.message}{allowed}"


def validate(raw):
    """Validate a case dict and return a copy with all defaults filled in."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise CaseError(f"a case file must hold a mapping of keys to values, not {type(raw).__name__}")
    case = copy.deepcopy(raw)
    errors = sorted(_Validator(schema()).iter_errors(case), key=lambda e: list(e.absolute_path))
    if errors:
        raise CaseError("invalid case: " + "; ".join(_describe(e) for e in errors))
    check_scene(case)
    if case["scene"] != "couette":  # couette derives its own scales (solver/scenes/flow.py)
        u = derive_units(case)  # cross-field checks
        if case["agglomerate"] != "none" and case["scene"] != "granular_box":
            from .scenes.flow import input_radius

            input_radius(case, u.a, u.nu)  # the radius calibration covers this a and nu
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
    if scene == "channel" and case["agglomerate"] != "none" and case["phi"] <= 0:
        raise CaseError(f"phi = {case['phi']} with agglomerate {case['agglomerate']}: allowed range (0, 0.3]")


def derive_units(case):
    """Lattice parameters of a validated channel case (raises CaseError naming the field)."""
    res = case["resolution"]
    try:
        return units_mod.channel_units(
            Re_w=case["Re_w"], a=res["a"], a_over_H=case["a_over_H"], L_over_H=case["L_over_H"],
            density_ratio=case["density_ratio"], h_over_H=case["h_over_H"], w_over_L=case["w_over_L"],
            contraction=case["contraction"], steps_per_shear_time=res["steps_per_shear_time"],
            mach_cap=case["mach_cap"], mach_target=res["mach"], collision_model=case["collision"]["model"],
            magic=case["collision"]["magic"],
        )
    except units_mod.UnitsError as err:
        raise CaseError(f"invalid case: {err}") from None
