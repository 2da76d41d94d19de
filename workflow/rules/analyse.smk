rule summary_single_phase:
    input:
        expand("results/{case}.nc", case=SINGLE_PHASE),
    output:
        "results/summary_single_phase.csv",
    log:
        "results/logs/summary_single_phase.log",
    script:
        "../scripts/summary_single_phase.py"


rule summary_particles:
    input:
        expand("results/{case}.nc", case=PARTICLE),
    output:
        "results/summary_particles.csv",
    log:
        "results/logs/summary_particles.log",
    script:
        "../scripts/summary_particles.py"


rule figures_particles:
    input:
        expand("results/{case}.nc", case=PARTICLE),
    output:
        timeseries="results/figures/fn_timeseries.png",
        pdf="results/figures/fn_pdf.png",
        flow=expand("results/figures/flow_{case}.png", case=PARTICLE),
    log:
        "results/logs/figures_particles.log",
    script:
        "../scripts/figures_particles.py"
