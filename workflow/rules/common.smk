import os

from snakemake.utils import validate

validate(config, os.path.join(workflow.basedir, "workflow/schemas/config.schema.yaml"), set_default=True)

CASES = config["cases"]


wildcard_constraints:
    case="|".join(CASES),


def case_file(wildcards):
    return os.path.join(config["case_dir"], f"{wildcards.case}.yaml")
