# aggloforce workflow: the 3 x 3 x 3 parameter study (config/config.yaml: study axes x profile),
# one solver job per case, then tables, Figures 2-6 and the breakage outlook. Rules only wire
# `python -m solver ...` and small reading scripts (workflow/scripts/).
from snakemake.utils import min_version

min_version("8.0")


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/simulate.smk"
include: "workflow/rules/analyse.smk"
include: "workflow/rules/speed_vs_error.smk"


rule all:
    input:
        TARGETS,
    default_target: True
