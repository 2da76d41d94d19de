"""The parameter study as axes: one case per point of agglomerate x phi x h_over_H.

Pure Python (no Snakemake), used by ``workflow/rules/common.smk`` when the DAG is built and by
the tests; the cases are validated, and their cost estimated, by the solver in-process
(``solver.case.settings``, ``solver.case.cost``). A case is the ``profile`` of the workflow config, deep-merged with the per-axis-value
``overrides`` (in axis order), with the three axis keys set to the point's values. With
``replicas: R`` every point runs R times as independent jobs with the seeds ``seed``, ``seed + 1``,
…, ``seed + R - 1`` (``seed`` the profile's): replica 1 keeps the point's name, replica k > 1 is
``<point>_r<k>`` (:func:`replica_name`); the points of ``replicas_at`` run their own number of
replicas (:func:`replicas_at`). The case file of a job holds the *resolved* case (every key,
the solver's defaults filled in: :func:`case_text` of ``Settings.case``), so a changed default
changes the file and reruns the case.
"""
import copy
import itertools
import math
import os

import yaml

from solver.case import schema as case_schema
from solver.case.settings import deep_merge

AXES = ("agglomerate", "phi", "h_over_H")
WORKFLOW_KEYS = ("threads",)  # keys an override may hold besides case keys


def case_id(agglomerate, phi, h_over_H):
    """Name of one study point, e.g. ``quadruplet_phi0.062_h0.2`` (``h0`` for the uniform channel)."""
    return f"{agglomerate}_phi{float(phi):g}_h{float(h_over_H):g}"


def _same(key, value):
    """Whether an override key (YAML may read ``0.031`` as float or ``"0.031"`` as str) names ``value``."""
    if isinstance(value, str):
        return str(key) == value
    try:
        return math.isclose(float(key), float(value), rel_tol=0, abs_tol=1e-12)
    except (TypeError, ValueError):
        return False


def override_for(overrides, axis, value):
    """The override block of one axis value (empty if none)."""
    for key, block in (overrides or {}).get(axis, {}).items():
        if _same(key, value):
            return block
    return {}


def study_points(study):
    """The points of the product of the axes, in the order agglomerate, phi, h_over_H."""
    return list(itertools.product(*(study[axis] for axis in AXES)))


def point_case(config, point):
    """(raw case dict, threads) of one study point; the case is what the solver job reads."""
    raw = copy.deepcopy(config.get("profile") or {})
    threads = config.get("threads", 1)
    for axis, value in zip(AXES, point):
        block = dict(override_for(config.get("overrides"), axis, value))
        threads = block.pop("threads", threads)
        raw = deep_merge(raw, block)
    return _at_point(raw, point), int(threads)


def _at_point(raw, point):
    """The case ``raw`` (changed in place) at the study point: its axis values, the channel scene
    unless given, and one snapshot at the end of the run unless the profile chooses its own times."""
    raw.update(dict(zip(AXES, point)))
    raw.setdefault("scene", "channel")
    sampling = raw.setdefault("sampling", {})
    duration = raw.get("time")
    if "snapshots" not in sampling and duration:
        sampling["snapshots"] = [round(float(duration.get("spinup", 0)) + float(duration.get("stats", 0)), 9)]
    return raw


def replica_name(point_name, k):
    """Name of replica ``k`` (1, 2, ...) of a study point: the point's own name for k = 1 (so a
    study of one replica keeps its names and results), ``<point>_r<k>`` beyond."""
    return point_name if k == 1 else f"{point_name}_r{k}"


def _count(value, key, allowed):
    """A replica count: an integer >= 1 (an integral float taken as one); else ValueError naming
    ``key``."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{key} = {value!r}: not allowed (allowed: {allowed})")
    return value


def _no_seed_per_axis(config, r):
    """With ``r`` > 1 replicas of a point, a ``seed`` set per axis value in ``overrides`` would give
    every replica of those points one seed: ValueError naming the key."""
    if r <= 1:
        return
    for axis, blocks in (config.get("overrides") or {}).items():
        for value, block in (blocks or {}).items():
            if "seed" in (block or {}):
                raise ValueError(
                    f"overrides.{axis}.{value}.seed: with replicas = {r} the replicas of every point run the "
                    f"seeds profile.seed .. profile.seed + {r - 1}; an explicit seed per axis value would be one seed "
                    "repeated in every replica of those points: set the seed in the profile only")


def _point_key(point):
    """A study point as a hashable key: (agglomerate, phi, h_over_H), the numbers as floats."""
    return point[0], float(point[1]), float(point[2])


def replicas_of(config):
    """The ``replicas`` key (an integer >= 1; default 1). A value of 0, a negative number or a
    non-integer, and (with more than one replica) a ``seed`` set per axis value in ``overrides``
    (which would give every replica of those points the same seed) raise ValueError naming the key."""
    r = _count(config.get("replicas", 1), "replicas", "an integer >= 1, the independent runs per point")
    _no_seed_per_axis(config, r)
    return r


def replicas_at(config, replicas=None):
    """{point: R} of the study points that run another number of replicas than ``replicas`` (the
    ``replicas`` key, :func:`replicas_of`): the ``replicas_at`` blocks, each ``{replicas: R,
    points: [[agglomerate, phi, h_over_H], ...]}``, where the seed makes its claims. A point that
    is not on the study's axes, a point named twice, or R not an integer >= 1 raises ValueError
    naming the block."""
    base = replicas_of(config) if replicas is None else replicas
    on_axes = {_point_key(p) for p in study_points(config["study"])}
    out = {}
    for i, block in enumerate(config.get("replicas_at") or []):
        r = _count(block.get("replicas"), f"replicas_at[{i}].replicas", "an integer >= 1")
        for point in block.get("points") or []:
            key = _point_key(point)
            if key not in on_axes:
                raise ValueError(f"replicas_at[{i}].points: {list(point)} is not a point of the study's axes "
                                 f"(agglomerate {config['study']['agglomerate']}, phi {config['study']['phi']}, "
                                 f"h_over_H {config['study']['h_over_H']}; a --configfile that changes the axes "
                                 "sets its own replicas_at, [] for none)")
            if key in out:
                raise ValueError(f"replicas_at[{i}].points: {list(point)} is named twice")
            out[key] = r
    _no_seed_per_axis(config, max([base, *out.values()]))
    return out


def interval_replicas(config):
    """The smallest number of replicas, above one, of a point of the study: the fewest replicas
    that any interval of the tables comes from (what ``tests/test_coverage.py`` checks); None when
    every point runs once."""
    base = replicas_of(config)
    counts = {base, *replicas_at(config, base).values()}
    above = sorted(r for r in counts if r > 1)
    return above[0] if above else None


def _base_seed(raw):
    """The seed of a case (the schema's default where the profile does not set one)."""
    return int(raw.get("seed", case_schema.schema()["properties"]["seed"]["default"]))


def _replicas(out, name, raw, R, threads):
    """Replicas 1..R of the case ``raw`` into ``out``, named as :func:`replica_name`, replica k with
    the case's seed + k - 1."""
    seed = _base_seed(raw)
    for k in range(1, R + 1):
        out[replica_name(name, k)] = ({**copy.deepcopy(raw), "seed": seed + k - 1}, threads)


def study_cases(config):
    """{id: (raw case, threads)} of every study point and replica (:func:`replicas_of`, or the
    point's own count of :func:`replicas_at`), in axis order, replicas of a point together;
    replica k runs the profile's seed + k - 1."""
    out = {}
    replicas = replicas_of(config)
    own = replicas_at(config, replicas)
    for point in study_points(config["study"]):
        raw, threads = point_case(config, point)
        _replicas(out, case_id(*point), raw, own.get(_point_key(point), replicas), threads)
    return out


def extra_cases(config, root="."):
    """{name: (raw case, threads)} of the single cases of ``config['cases']`` (files in ``case_dir``)."""
    out = {}
    case_dir = config.get("case_dir", "config/cases")
    for name in config.get("cases") or []:
        path = os.path.join(root, case_dir, f"{name}.yaml") if not os.path.isabs(case_dir) else os.path.join(case_dir, f"{name}.yaml")
        try:
            with open(path) as fh:
                raw = yaml.safe_load(fh) or {}
        except FileNotFoundError:
            raise ValueError(f"cases: {name!r}: case file {path} does not exist") from None
        out[name] = (raw, int(config.get("threads", 1)))
    return out


def validate_all(cases, build):
    """{id: settings}; ``build`` is ``solver.case.settings.from_case``. A bad case raises ValueError
    naming the case id and (through the solver's message) the key and its allowed range."""
    done = {}
    for name, (raw, _) in cases.items():
        try:
            done[name] = build(raw)
        except ValueError as err:
            raise ValueError(f"case {name!r}: {err}") from None
    return done


def case_text(case):
    """The YAML text of a case file (stable: sorted keys, so an unchanged case gives the same text).
    The workflow writes the resolved case (``Settings.case``: every key, defaults filled in by the
    solver's schema), so that a changed default changes the text, and the job reruns."""
    return yaml.safe_dump(case, sort_keys=True, default_flow_style=False)


def resources(units, threads, margin=1.5):
    """Scheduler resources of one solver job from its cost estimate (``solver.case.cost.estimate``):
    mem_mb and runtime (minutes) with a safety margin."""
    mem_mb = int(math.ceil(float(units["memory_mb"]) * margin))
    runtime = int(math.ceil(float(units["runtime_s_per_thread_estimate"]) / max(threads, 1) * margin / 60.0)) + 10
    return dict(mem_mb=max(mem_mb, 1000), runtime=runtime)


def resolution_points(res):
    """{radius: points} of the resolution check: every point of ``points`` at every radius of
    ``radii``, except at the radii of ``only_at`` (radius -> points, for cost), which run the points
    named there. A radius of ``only_at`` that is not in ``radii``, or a point there that is not in
    ``points``, raises ValueError naming it."""
    points = [tuple(p) for p in res["points"]]
    on = {_point_key(p) for p in points}
    out = {a: points for a in res["radii"]}
    for key, pts in (res.get("only_at") or {}).items():
        radius = next((a for a in res["radii"] if _same(key, a)), None)
        if radius is None:
            raise ValueError(f"only_at.{key}: not one of the radii {res['radii']}")
        for p in pts:
            if _point_key(p) not in on:
                raise ValueError(f"only_at.{key}: point {list(p)} is not one of the points {[list(q) for q in points]}")
        out[radius] = [tuple(p) for p in pts]
    return out


def resolution_cases(res):
    """{id: (raw case, threads)} of the resolution check (``config/resolution.yaml``): the points of
    each radius a (:func:`resolution_points`), ``replicas`` runs each (seeds profile.seed .., names
    as :func:`replica_name`), with the profile and ``steps_per_shear_time_at_a3 * a / 3`` steps per
    1/gamma_w (the Mach number of a = 3), named like ``res_a6_quadruplet_phi0.062_h0.3``."""
    out = {}
    R = _count(res.get("replicas", 1), "replicas", "an integer >= 1, the independent runs per point and radius")
    for a, points in resolution_points(res).items():
        steps = round(float(res["steps_per_shear_time_at_a3"]) * float(a) / 3.0)
        for point in points:
            raw = _at_point(deep_merge(res["profile"], {"resolution": {"a": a, "steps_per_shear_time": steps}}), point)
            _replicas(out, f"res_a{float(a):g}_{case_id(*point)}", raw, R, int(res.get("threads", 1)))
    return out


def breakage_name(point, mode, strength):
    """Name of one breakage case, e.g. ``brk_quadruplet_phi0.062_h0.3_t22.39`` (``t`` tensile,
    ``c`` compressive: the finite strength's mode, then its value)."""
    return f"brk_{case_id(*point)}_{mode[0]}{float(strength):g}"


def breakage_cases(brk):
    """{id: (raw case, threads)} of the breakage study (``config/breakage.yaml``): each point with
    each strength of its agglomerate (``strengths``) as the one finite bond strength of mode
    ``mode`` (the others stay unbreakable, the solver's default), on the profile of the file."""
    out = {}
    mode = brk.get("mode", "tensile")
    strengths = brk["strengths"]
    for point in brk["points"]:
        if point[0] not in strengths:
            raise ValueError(f"strengths: no strengths for agglomerate {point[0]!r} of point {list(point)} "
                             f"(have {sorted(strengths)})")
        for s in strengths[point[0]]:
            raw = _at_point(deep_merge(brk["profile"], {"bonds": {mode: float(s)}}), point)
            name = breakage_name(point, mode, s)
            if name in out:
                raise ValueError(f"strengths: {point[0]}: strength {s!r} is listed twice")
            out[name] = (raw, int(brk.get("threads", 1)))
    return out


def breakage_references(brk):
    """The default study's point (unbreakable bonds) of every breakage point: {breakage point id
    ``case_id``: point}. Its result ``results/runs/<case_id>.nc`` gives the first-passage outlook."""
    return {case_id(*p): tuple(p) for p in brk["points"]}
