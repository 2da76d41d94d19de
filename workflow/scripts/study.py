"""The parameter study as axes: one case per point of agglomerate x phi x h_over_H.

Pure Python (no Snakemake), used by ``workflow/rules/common.smk`` when the DAG is built and by
the tests. A case is the ``profile`` of the workflow config, deep-merged with the per-axis-value
``overrides`` (in axis order), with the three axis keys set to the point's values.
"""
import copy
import itertools
import math
import os

import yaml

AXES = ("agglomerate", "phi", "h_over_H")
WORKFLOW_KEYS = ("threads",)  # keys an override may hold besides case keys


def case_id(agglomerate, phi, h_over_H):
    """Name of one study point, e.g. ``quadruplet_phi0.062_h0.2`` (``h0`` for the uniform channel)."""
    return f"{agglomerate}_phi{float(phi):g}_h{float(h_over_H):g}"


def deep_merge(base, over):
    """A copy of ``base`` with ``over`` merged in: nested dicts merge key by key, anything else replaces."""
    out = copy.deepcopy(base)
    for key, value in (over or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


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
    case = copy.deepcopy(config.get("profile") or {})
    threads = config.get("threads", 1)
    for axis, value in zip(AXES, point):
        block = dict(override_for(config.get("overrides"), axis, value))
        threads = block.pop("threads", threads)
        case = deep_merge(case, block)
    case.update(dict(zip(AXES, point)))
    case["scene"] = case.get("scene", "channel")
    sampling = case.setdefault("sampling", {})
    if "snapshots" not in sampling and "time" in case:
        # one snapshot at the end of the run unless the profile chooses its own times
        sampling["snapshots"] = [round(float(case["time"].get("spinup", 0)) + float(case["time"].get("stats", 0)), 9)]
    return case, int(threads)


def study_cases(config):
    """{id: (raw case, threads)} of every study point, in axis order."""
    out = {}
    for point in study_points(config["study"]):
        out[case_id(*point)] = point_case(config, point)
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


def validate_all(cases, validate):
    """{id: validated case}; ``validate`` is ``solver.case.validate``. A bad case raises ValueError
    naming the case id and (through the solver's message) the key and its allowed range."""
    done = {}
    for name, (raw, _) in cases.items():
        try:
            done[name] = validate(raw)
        except ValueError as err:
            raise ValueError(f"case {name!r}: {err}") from None
    return done


def case_text(raw):
    """The YAML text of a case file (stable: sorted keys, so an unchanged case gives the same text)."""
    return yaml.safe_dump(raw, sort_keys=True, default_flow_style=False)


def fallback_units(case, lattice):
    """Cost of a case from its lattice (``solver.case.derive_units``) when ``solver units --json``
    is not available: node count, steps, memory of two population copies plus the fields."""
    nodes = int(lattice.H) * int(lattice.H) * int(lattice.L)
    steps = (case["time"]["spinup"] + case["time"]["stats"]) * lattice.steps_per_shear_time
    width = 4 if case.get("precision", "float32") == "float32" else 8
    memory_mb = nodes * (2 * 19 * width + 16 * 8) / 1e6 + 400.0
    # ~5 MLUPS per thread for the coupled solver is a deliberately slow guess (runtime is a limit)
    return dict(nodes=nodes, steps=steps, memory_mb=memory_mb, runtime_s_per_thread_estimate=steps * nodes / 5e6)


def resources(units, threads, margin=1.5):
    """Scheduler resources of one solver job: mem_mb and runtime (minutes) with a safety margin."""
    mem_mb = int(math.ceil(float(units["memory_mb"]) * margin))
    runtime = int(math.ceil(float(units["runtime_s_per_thread_estimate"]) / max(threads, 1) * margin / 60.0)) + 10
    return dict(mem_mb=max(mem_mb, 1000), runtime=runtime)


def units_json(raw, cli_main):
    """``python -m solver units CASE --json`` of a raw case, run in-process through ``cli_main``
    (``solver.cli.main``); None if the command is not available or fails."""
    import contextlib
    import io
    import json
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "case.yaml")
        with open(path, "w") as fh:
            fh.write(case_text(raw))
        out, err = io.StringIO(), io.StringIO()
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                rc = cli_main(["units", path, "--json"])
        except SystemExit as exc:  # argparse: unknown option --json
            rc = exc.code
        except Exception:  # noqa: BLE001 - any failure falls back to the formula
            return None
    if rc not in (0, None):
        return None
    try:
        data = json.loads(out.getvalue())
    except ValueError:
        return None
    return data if {"memory_mb", "runtime_s_per_thread_estimate"} <= set(data) else None
