# Configuration -> cases, at DAG build. Every case (study points and extra single cases) is validated
# by the solver's case schema here, so a bad key or value stops the workflow before any job starts.
import os
import re
import sys

import yaml

from snakemake.utils import validate

sys.path.insert(0, os.path.join(workflow.basedir, "workflow", "scripts"))
import study  # noqa: E402  (workflow/scripts/study.py)
from solver.case import cost  # noqa: E402
from solver.case import settings as settings_mod  # noqa: E402

validate(config, os.path.join(workflow.basedir, "workflow", "schemas", "config.schema.yaml"), set_default=True)

STUDY = study.study_cases(config)
EXTRA = study.extra_cases(config, root=workflow.basedir)
if set(STUDY) & set(EXTRA):
    raise ValueError(f"cases: {sorted(set(STUDY) & set(EXTRA))} also name study points; rename them")
# the resolution check (target `resolution`, workflow/rules/resolution.smk): its own file, so that
# every --configfile of the study shares it
RES_FILE = config.get("resolution_file") or os.path.join(workflow.basedir, "config", "resolution.yaml")
with open(RES_FILE) as _fh:
    RES = yaml.safe_load(_fh)
validate(RES, os.path.join(workflow.basedir, "workflow", "schemas", "resolution.schema.yaml"), set_default=True)
RESOLUTION = study.resolution_cases(RES)
# the breakage study (target `breakage`, workflow/rules/breakage.smk): finite-strength bonds, its own
# file too; it also needs the default study's unbreakable run of each of its points (the outlook),
# a study case (or, if a --configfile dropped that point, the same point on the study's profile)
BRK_FILE = config.get("breakage_file") or os.path.join(workflow.basedir, "config", "breakage.yaml")
with open(BRK_FILE) as _fh:
    BRK = yaml.safe_load(_fh)
validate(BRK, os.path.join(workflow.basedir, "workflow", "schemas", "breakage.schema.yaml"), set_default=True)
BREAKAGE = study.breakage_cases(BRK)
BREAKAGE_REFERENCE = {name: STUDY.get(name) or study.point_case(config, point)
                      for name, point in study.breakage_references(BRK).items()}
ALL = {**BREAKAGE_REFERENCE, **STUDY, **EXTRA, **RESOLUTION, **BREAKAGE}
SPECS = study.validate_all(ALL, settings_mod.from_case)
SINGLE_PHASE = [c for c in EXTRA if not SPECS[c].has_spheres]
PARTICLE = list(STUDY) + [c for c in EXTRA if SPECS[c].has_spheres]
# the resolved case (every key, the solver's defaults filled in): a changed default reruns the case
CASE_TEXT = {name: study.case_text(SPECS[name].case) for name in ALL}
THREADS = {name: threads for name, (_, threads) in ALL.items()}
# a resolution case whose resolved case is a study run's (a = 3 with the study's profile and seed)
# reads that run instead of running it again
_STUDY_BY_TEXT = {CASE_TEXT[name]: name for name in STUDY}
RESOLUTION_RUNS = [_STUDY_BY_TEXT.get(CASE_TEXT[name], name) for name in RESOLUTION]


RESOURCES = {name: study.resources(cost.estimate(SPECS[name]), THREADS[name]) for name in ALL}


def run_path(name, ext):
    return f"results/runs/{name}.{ext}"


def compiled_marker(wildcards):
    """The warm-up marker a solver job waits for: the breakage cases' own (their bond kernels)."""
    return ancient("results/.kernels_compiled_breakage" if wildcards.name in BREAKAGE else "results/.kernels_compiled")


def point_path(point):
    return run_path(study.case_id(*point), "nc")


FIG = config["figures"]
FIGURE_INPUTS = sorted(
    {point_path(p) for key in ("fig5_phi", "fig5_geometry", "fig5_shape", "flow_contracted") for p in FIG[key]}
    | {point_path(FIG["flow_uniform"])}
)
# a panel whose point is not in the study is drawn as "absent" (no input is requested for it)
FIGURE_INPUTS = [p for p in FIGURE_INPUTS if os.path.basename(p)[:-3] in STUDY]
STUDY_NC = [run_path(name, "nc") for name in STUDY]
PARTICLE_NC = [run_path(name, "nc") for name in PARTICLE]
SINGLE_PHASE_NC = [run_path(name, "nc") for name in SINGLE_PHASE]
STOP = "" if config["stop_after_steps"] is None else f" --stop-after-steps {config['stop_after_steps']}"

TARGETS = [
    "results/tables/summary.csv",
    "results/tables/summary.md",
    "results/tables/trends.csv",
    "results/tables/trends.md",
    "results/tables/trends_detail.csv",
    "results/tables/breakage.csv",
    "results/tables/breakage.md",
    "results/figures/breakage_rate.pdf",
]
TARGETS += [f"results/figures/fig{n}.pdf" for n in (2, 3, 4, 5, 6)]
if SINGLE_PHASE:
    TARGETS.append("results/tables/summary_single_phase.csv")
if not PARTICLE:
    TARGETS = ["results/tables/summary_single_phase.csv"]


wildcard_constraints:
    name="|".join(map(re.escape, ALL)) or "no-case",
