"""The typed settings (``solver/case/settings.py``), the one reader of the validated case: what the
builder refuses before any compute (non-finite numbers, by one schema rule), what it derives once
(input radius, agglomerate count, cost), and the layering it keeps (no import cycle, nothing
else indexes the case dict, validation loads neither the fluid nor the immersed boundary)."""
import ast
import dataclasses
import math
import os
import re
import subprocess
import sys

import pytest

from solver.case import schema as case_mod
from solver.case import cost
from solver.case import settings as settings_mod
from solver.case import units as units_mod
from solver.lbm import geometry
from solver.particles import packing
from solver.particles.params import PREFACTOR_CHOICES

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOUBLETS = {"agglomerate": "doublet", "phi": 0.062, "resolution": {"a": 3, "steps_per_shear_time": 500},
            "ibm": {"n_iter": 1}}


def _number_paths(sch, prefix=()):
    """Dotted paths (and, for arrays of numbers, the first item) of every numeric key of the schema."""
    out = []
    for name, sub in sch.get("properties", {}).items():
        path = prefix + (name,)
        types = sub.get("type", [])
        types = [types] if isinstance(types, str) else types
        if sub.get("type") == "object":
            out += _number_paths(sub, path)
        elif "number" in types or "integer" in types:
            out.append(path)
        elif sub.get("type") == "array" and sub.get("items", {}).get("type") == "number":
            out.append(path + (0,))
        elif "oneOf" in sub:
            out.append(path)
    return out


def _with(raw, path, value):
    """A copy of ``raw`` with ``value`` at ``path`` (an int last: the first item of a list)."""
    if isinstance(path[-1], int):
        path, value = path[:-1], [value]
    raw = dict(raw)
    node = raw
    for key in path[:-1]:
        node[key] = dict(node.get(key, {}))
        node = node[key]
    node[path[-1]] = value
    return raw


NUMBER_PATHS = _number_paths(case_mod.schema())


def _sub_schema(path):
    sch = case_mod.schema()
    for key in path:
        sch = sch["properties"][key] if not isinstance(key, int) else sch["items"]
    return sch


#: the keys whose schema opts into +infinity (``x-allow-infinity``: bond strengths, inf = no limit)
INFINITE_OK = {path for path in NUMBER_PATHS if _sub_schema(path).get("x-allow-infinity")}


def test_every_numeric_key_of_the_schema_is_found():
    names = {".".join(str(p) for p in path) for path in NUMBER_PATHS}
    assert {"phi", "sampling.every", "time.stats", "resolution.mach", "sampling.snapshots.0",
            "statistics.thresholds.0", "interactions.s0_over_a", "seed", "box_over_a"} <= names
    assert len(names) > 30
    assert {".".join(p) for p in INFINITE_OK} == {"bonds.tensile", "bonds.compressive", "bonds.tangential", "bonds.moment"}


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_every_numeric_key_refuses_non_finite_values_naming_the_key(bad):
    for path in NUMBER_PATHS:
        if bad == math.inf and path in INFINITE_OK:
            raw = _with({"scene": "channel", "agglomerate": "doublet"}, path, bad)
            assert case_mod.validate(raw) is not None  # accepted: infinity means no limit
            continue
        raw = _with({"scene": "channel"}, path, bad)
        where = ".".join(str(p) for p in path)
        with pytest.raises(case_mod.CaseError) as err:
            case_mod.validate(raw)
        msg = str(err.value)
        assert where in msg, (where, msg)
        assert "finite" in msg or "is not of type" in msg or "allowed" in msg, (where, msg)


def test_nan_reports_the_allowed_range():
    with pytest.raises(case_mod.CaseError, match=r"phi = nan: nan is not a finite number \(allowed: >= 0, <= 0.3\)"):
        case_mod.validate({"phi": math.nan})


def test_infinity_is_accepted_only_where_the_schema_says_so():
    sch = {"type": "object", "properties": {"x": {"type": "number", "x-allow-infinity": True},
                                            "y": {"type": "number"}}}
    v = case_mod._Validator(sch)
    assert not list(v.iter_errors({"x": math.inf}))
    assert list(v.iter_errors({"x": math.nan})) and list(v.iter_errors({"y": math.inf}))


def test_the_cli_refuses_nan_and_inf_before_any_compute(tmp_path, cli):
    for text, key in (("phi: .nan\n", "phi"), ("sampling: {every: .nan}\n", "sampling.every"),
                      ("time: {stats: .inf}\n", "time.stats")):
        path = tmp_path / "bad.yaml"
        path.write_text("agglomerate: doublet\n" + text)
        r = cli("run", path, "--out", tmp_path / "out.nc", cwd=tmp_path)
        assert r.returncode == 2, r.stderr
        assert key in r.stderr and "finite" in r.stderr and "Traceback" not in r.stderr
        assert not (tmp_path / "out.nc").exists()


def test_settings_are_frozen_and_typed():
    s = settings_mod.from_case(DOUBLETS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.phi = 0.1
    assert isinstance(s.time, settings_mod.Schedule) and isinstance(s.sampling.snapshots, tuple)
    assert s.ibm.forcing.n_iter == 1 and s.ibm.forcing.warm_start and s.ibm.calibrated
    assert 2.6 < s.ibm.a_input < 3.0  # calibrated: a = 3 needs a smaller input radius
    uncal = settings_mod.with_overrides(s, {"ibm": {"calibrated": False}})
    assert uncal.ibm.a_input == 3.0 and uncal.phi == s.phi


def test_schema_and_laws_allow_the_same_prefactors():
    enum = case_mod.schema()["properties"]["interactions"]["properties"]["prefactor"]["enum"]
    assert tuple(enum) == PREFACTOR_CHOICES


@pytest.mark.parametrize("h, contraction", [(0.0, "one-sided"), (0.3, "one-sided"), (0.2, "symmetric")])
def test_channel_fluid_count_without_the_mask(h, contraction):
    u = units_mod.channel_units(channel=units_mod.Channel(h_over_H=h, contraction=contraction), resolution=units_mod.Resolution(a=2, steps_per_shear_time=400))
    assert geometry.channel_fluid_count(u) == geometry.channel(u).fluid_count


def test_cost_counts_the_agglomerates_the_run_places():
    s = settings_mod.from_case({**DOUBLETS, "h_over_H": 0.2})
    fluid = geometry.channel(s.units).fluid_count
    n, _ = packing.count_for_fraction(s.phi, "doublet", s.units.a, fluid)
    est = cost.estimate(s)
    assert est["spheres"] == 2 * n and est["steps"] == s.time.steps(s.units.steps_per_shear_time)[1]


def _imports(path, module, modules):
    """The solver modules ``module`` imports (module level and inside functions): ``from X import
    y`` counts the module X.y where there is one, else X; a package a module sits in is not
    counted (Python initialises it first anyway)."""
    pkg = module if path.endswith("__init__.py") else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(open(path).read())):
        if isinstance(node, ast.ImportFrom):
            base = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else [])) if node.level else node.module
            for a in node.names:
                out.add(f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if not module.startswith(m + ".")}


def test_the_import_graph_of_the_solver_has_no_cycle():
    mods = {}
    for dirpath, _, files in os.walk(os.path.join(ROOT, "solver")):
        for f in files:
            if f.endswith(".py"):
                p = os.path.join(dirpath, f)
                m = os.path.relpath(p, ROOT)[:-3].replace(os.sep, ".").removesuffix(".__init__")
                mods[m] = p
    graph = {m: {d for d in _imports(p, m, mods) if d in mods and d != m} for m, p in mods.items()}
    state, stack, cycles = {}, [], []

    def visit(u):
        state[u] = 1
        stack.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == 1:
                cycles.append(stack[stack.index(v):] + [v])
            elif v not in state:
                visit(v)
        stack.pop()
        state[u] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, [" -> ".join(c) for c in cycles]


def test_nothing_but_the_builder_and_validation_indexes_the_case():
    pattern = re.compile(r"\bcase\[|\bcase\.get\(")
    hits = []
    for top in ("solver", "workflow", "scripts"):
        for dirpath, _, files in os.walk(os.path.join(ROOT, top)):
            for f in files:
                p = os.path.join(dirpath, f)
                rel = os.path.relpath(p, ROOT)
                if not f.endswith((".py", ".smk")) or rel in ("solver/case/schema.py", "solver/case/settings.py"):
                    continue
                hits += [f"{rel}:{i}" for i, line in enumerate(open(p), 1) if pattern.search(line)]
    assert not hits, hits


def test_validation_loads_neither_the_fluid_nor_the_immersed_boundary():
    code = ("import sys; from solver.case import settings; "
            "settings.from_case({'agglomerate': 'doublet', 'resolution': {'a': 3, 'steps_per_shear_time': 500}}); "
            "heavy = [m for m in ('numba', 'solver.ibm.ibm', 'solver.lbm.fluid', 'solver.lbm.kernels') if m in sys.modules]; "
            "print(heavy); sys.exit(1 if heavy else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
