# The breakage study with finite-strength bonds: `snakemake --cores 2 breakage` runs every point of
# config/breakage.yaml with every bond strength of its agglomerate (solver jobs of rule run_case,
# named brk_<point>_t<strength>, e.g. brk_quadruplet_phi0.062_h0.3_t22.39) and, if missing, the
# default study's unbreakable run of each point (results/runs/<point>.nc: the first-passage
# outlook beside the measured rate); then writes docs/breakage.md with its CSV and figures
# (generated; commit them). The first-passage outlook of the whole study is rule breakage_outlook.
rule breakage:
    input:
        runs=[run_path(name, "nc") for name in BREAKAGE],
        references=[run_path(name, "nc") for name in BREAKAGE_REFERENCE],
    output:
        doc="docs/breakage.md",
        csv="docs/data/breakage.csv",
        intact="docs/figures/breakage/intact_fraction.png",
        survival="docs/figures/breakage/survival.png",
        fragments="docs/figures/breakage/fragments.png",
        positions="docs/figures/breakage/failure_positions.png",
    params:
        config=BRK,
        # the sensitivity table of scripts/breakage_sensitivity.py (rendered when present)
        sensitivity=os.path.join(workflow.basedir, "docs", "data", "breakage-sensitivity.csv"),
    log:
        "results/logs/breakage.log",
    conda:
        "../envs/aggloforce.yaml"
    script:
        "../scripts/breakage_study.py"
