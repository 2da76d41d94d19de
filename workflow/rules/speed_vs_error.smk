# The speed-against-error study: `snakemake --cores 2 speed_vs_error` (quick variant) or
# `... --config speed_vs_error_variant=full`. Each run is one `python -m solver validate` job
# (one thread, two at a time); the report rule gathers their records into the table (and a copy
# under docs/data/ to commit), one figure per problem and docs/speed-vs-error.md. Runs and knobs: config/speed_vs_error.yaml (its own file,
# so that every --configfile of the study shares it; validated against its schema).
import yaml  # noqa: E402

import sve  # noqa: E402  (workflow/scripts/sve.py)

SVE_FILE = config.get("speed_vs_error_file") or os.path.join(workflow.basedir, "config", "speed_vs_error.yaml")
with open(SVE_FILE) as _fh:
    SVE = yaml.safe_load(_fh)
validate(SVE, os.path.join(workflow.basedir, "workflow", "schemas", "speed_vs_error.schema.yaml"))
SVE_VARIANT = config.get("speed_vs_error_variant") or SVE["variant"]
SVE_RUNS = sve.runs(SVE, SVE_VARIANT)
SVE_PROBLEMS = sorted({p for p, _ in SVE_RUNS})


rule sve_run:
    output:
        "results/speed_vs_error/runs/{problem}/{tag}.json",
    log:
        "results/logs/speed_vs_error/{problem}_{tag}.log",
    params:
        args=lambda w: sve.cli_args(SVE_RUNS[(w.problem, w.tag)]),
    threads: 1
    conda:
        "../envs/aggloforce.yaml"
    shell:
        "python -m solver validate {wildcards.problem} {params.args} --threads 1 --json {output} > {log} 2>&1"


rule speed_vs_error:
    input:
        [f"results/speed_vs_error/runs/{p}/{t}.json" for p, t in SVE_RUNS],
    output:
        table="results/speed_vs_error/table.csv",
        table_copy="docs/data/speed-vs-error.csv",
        doc="docs/speed-vs-error.md",
        figures=[f"docs/figures/speed-vs-error/{p}.png" for p in SVE_PROBLEMS],
    params:
        variant=SVE_VARIANT,
        profiles={name: os.path.join(workflow.basedir, "config", f"{f}.yaml") for name, f in (("default", "config"),
                                                                                          ("paper", "paper"))},
    log:
        "results/logs/speed_vs_error/report.log",
    conda:
        "../envs/aggloforce.yaml"
    script:
        "../scripts/speed_vs_error.py"
