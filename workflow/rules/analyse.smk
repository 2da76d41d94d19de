rule summary_single_phase:
    input:
        SINGLE_PHASE_NC,
    output:
        "results/tables/summary_single_phase.csv",
    log:
        "results/logs/summary_single_phase.log",
    conda:
        "../envs/aggloforce.yaml"
    script:
        "../scripts/summary_single_phase.py"


rule tables:
    input:
        PARTICLE_NC,
    output:
        summary_csv=report("results/tables/summary.csv", caption="../report/summary.rst", category="Tables"),
        summary_md="results/tables/summary.md",
        runs_csv="results/tables/summary_runs.csv",
        trends_csv=report("results/tables/trends.csv", caption="../report/trends.rst", category="Tables"),
        trends_md="results/tables/trends.md",
        trends_detail_csv="results/tables/trends_detail.csv",
    log:
        "results/logs/tables.log",
    conda:
        "../envs/aggloforce.yaml"
    script:
        "../scripts/tables.py"


# the breakage outlook from the first passages of the study's unbreakable runs (the new finite-strength
# study is the target `breakage`, workflow/rules/breakage.smk)
rule breakage_outlook:
    input:
        PARTICLE_NC,
    output:
        csv=report("results/tables/breakage.csv", caption="../report/breakage_table.rst", category="Breakage"),
        md="results/tables/breakage.md",
        pdf="results/figures/breakage_rate.pdf",
        png=report("results/figures/breakage_rate.png", caption="../report/breakage_figure.rst", category="Breakage"),
    params:
        ranges=config["breakage"],
        study=config["study"],
    log:
        "results/logs/breakage_outlook.log",
    conda:
        "../envs/aggloforce.yaml"
    script:
        "../scripts/breakage.py"


rule figures:
    input:
        STUDY_NC,
    output:
        **{f"fig{n}_pdf": f"results/figures/fig{n}.pdf" for n in (2, 3, 4, 5, 6)},
        **{
            f"fig{n}_png": report(f"results/figures/fig{n}.png", caption=f"../report/fig{n}.rst", category="Figures")
            for n in (2, 3, 4, 5, 6)
        },
    params:
        panels=config["figures"],
        study=config["study"],
    log:
        "results/logs/figures.log",
    conda:
        "../envs/aggloforce.yaml"
    script:
        "../scripts/figures.py"


# the study's report for the repository: `snakemake --cores 2 results_doc` writes the generated
# docs/results-default.md with the tables' CSV and the figures beside it (commit them)
REPORT_FIGURES = [f"fig{n}.png" for n in (2, 3, 4, 5, 6)] + ["breakage_rate.png"]


rule results_doc:
    input:
        runs=STUDY_NC,
        summary="results/tables/summary.csv",
        trends="results/tables/trends.csv",
        trends_detail="results/tables/trends_detail.csv",
        breakage="results/tables/breakage.csv",
        figures=[f"results/figures/{f}" for f in REPORT_FIGURES],
    output:
        doc="docs/results-default.md",
        summary_csv="docs/data/default-study/summary.csv",
        trends_csv="docs/data/default-study/trends.csv",
        trends_detail_csv="docs/data/default-study/trends_detail.csv",
        breakage_csv="docs/data/default-study/breakage.csv",
        figures=[f"docs/figures/{f}" for f in REPORT_FIGURES],
    params:
        root=workflow.basedir,
        # the --configfile overlays of this run, named in the report's title and command
        configfiles=[str(f) for f in (workflow.overwrite_configfiles or [])],
    log:
        "results/logs/results_doc.log",
    conda:
        "../envs/aggloforce.yaml"
    script:
        "../scripts/results_doc.py"
