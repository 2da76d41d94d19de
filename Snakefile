# aggloforce workflow: one solver job per case, then tables. The Snakefile only wires rules.
from snakemake.utils import min_version

min_version("8.0")


configfile: "config/config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/simulate.smk"
include: "workflow/rules/analyse.smk"


rule all:
    input:
        SUMMARIES,
    default_target: True
