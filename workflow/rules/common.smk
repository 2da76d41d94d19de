import os

from snakemake.utils import validate

validate(config, os.path.join(workflow.basedir, "workflow/schemas/config.schema.yaml"), set_default=True)

CASES = config["cases"]


def _load_cases():
    """Validate every case file before any job starts (solver.case names the bad key and range)."""
    from solver import case as case_mod

    loaded = {}
    for name in CASES:
        path = os.path.join(config["case_dir"], f"{name}.yaml")
        try:
            loaded[name] = case_mod.load(path)
        except case_mod.CaseError as err:
            raise ValueError(f"case {name!r}: {err}") from None
    return loaded


CASE_SPECS = _load_cases()
SINGLE_PHASE = [c for c in CASES if CASE_SPECS[c]["agglomerate"] == "none"]
PARTICLE = [c for c in CASES if CASE_SPECS[c]["agglomerate"] != "none"]
SUMMARIES = (["results/summary_single_phase.csv"] if SINGLE_PHASE else []) + (
    ["results/summary_particles.csv", "results/figures/fn_pdf.png"] if PARTICLE else []
)


wildcard_constraints:
    case="|".join(CASES),


def case_file(wildcards):
    return os.path.join(config["case_dir"], f"{wildcards.case}.yaml")
