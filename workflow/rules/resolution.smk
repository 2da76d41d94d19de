# The resolution check: `snakemake --cores 2 resolution` runs the points of config/resolution.yaml
# at each radius (solver jobs of rule run_case, named res_a<a>_<point>, with replicas _r<k>; a
# case identical to a study run, resolved settings and seed, reads that run) and writes
# docs/resolution.md with its CSV and figures (generated; commit them). Long at a = 6 on 2 cores:
# interrupt at any time, the next call resumes every case from its checkpoint.
rule resolution:
    input:
        [run_path(name, "nc") for name in RESOLUTION_RUNS],
    output:
        doc="docs/resolution.md",
        csv="docs/data/resolution.csv",
        verdicts_csv="docs/data/resolution-verdicts.csv",
        pdfs="docs/figures/resolution/pdfs.png",
        statistics="docs/figures/resolution/statistics.png",
    params:
        config=RES,
    log:
        "results/logs/resolution.log",
    conda:
        "../envs/aggloforce.yaml"
    script:
        "../scripts/resolution.py"
