# aggloforce workflow: the 3 x 3 x 3 parameter study (config/config.yaml: study axes x profile),
# one solver job per case, then tables, Figures 2-6 and the breakage outlook (rule breakage_outlook); extra targets
# speed_vs_error, resolution and breakage (finite-strength bonds). Rules only wire
# `python -m solver ...` and small reading scripts (workflow/scripts/).
import os

from snakemake.utils import min_version

min_version("8.0")


# The default study, wherever the workflow runs from (--directory): a --configfile is an overlay
# deep-merged over it (Snakemake's own rule), e.g. `study: {phi: [0.031, 0.062, 0.093, 0.124]}`.
configfile: os.path.join(workflow.basedir, "config", "config.yaml")


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/simulate.smk"
include: "workflow/rules/analyse.smk"
include: "workflow/rules/speed_vs_error.smk"
include: "workflow/rules/resolution.smk"
include: "workflow/rules/breakage.smk"


# trivial jobs run where the workflow runs, not on a cluster node
localrules:
    all,
    case_file,
    tables,
    breakage_outlook,
    results_doc,
    summary_single_phase,
    resolution,
    breakage,


rule all:
    input:
        TARGETS,
    default_target: True
