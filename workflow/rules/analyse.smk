rule summary_single_phase:
    input:
        expand("results/{case}.nc", case=CASES),
    output:
        "results/summary_single_phase.csv",
    log:
        "results/logs/summary_single_phase.log",
    script:
        "../scripts/summary_single_phase.py"
