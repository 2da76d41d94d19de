rule case_file:
    # the case a solver job runs, next to its result; the text is a param, so a changed profile
    # rewrites it (and reruns the case) while an unchanged one is left alone
    output:
        "results/runs/{name}.yaml",
    params:
        text=lambda w: CASE_TEXT[w.name],
    log:
        "results/logs/{name}.case.log",
    conda:
        "../envs/aggloforce.yaml"
    shell:
        # printf '%s' writes the (shell-quoted) text as it is; a shell job starts no new Snakemake
        # process (a run: block would parse the workflow again for every case)
        "printf '%s' {params.text:q} > {output}"


rule warmup:
    # compile (and cache) every numba kernel the cases use once, before parallel solver jobs race
    # to compile them; `ancient` in run_case: rerunning it (new cases) does not rerun old results
    input:
        expand("results/runs/{name}.yaml", name=[*STUDY, *EXTRA]),
    output:
        touch("results/.kernels_compiled"),
    log:
        "results/logs/warmup.log",
    conda:
        "../envs/aggloforce.yaml"
    shell:
        "python -m solver warmup {input} > {log} 2>&1"


rule warmup_breakage:
    # the same for the breakage study's cases (their bond kernels), apart from `warmup` so that the
    # default study neither writes nor compiles them
    input:
        expand("results/runs/{name}.yaml", name=list(BREAKAGE)),
    output:
        touch("results/.kernels_compiled_breakage"),
    log:
        "results/logs/warmup_breakage.log",
    conda:
        "../envs/aggloforce.yaml"
    shell:
        "python -m solver warmup {input} > {log} 2>&1"


rule run_case:
    input:
        case="results/runs/{name}.yaml",
        compiled=compiled_marker,
    output:
        "results/runs/{name}.nc",
    log:
        "results/logs/{name}.log",
    benchmark:
        "results/benchmarks/{name}.tsv"
    params:
        stop=STOP,
        part=lambda w, output: output[0].removesuffix(".nc") + ".part.nc",
    threads: lambda w: THREADS[w.name]
    resources:
        mem_mb=lambda w: RESOURCES[w.name]["mem_mb"],
        runtime=lambda w: RESOURCES[w.name]["runtime"],
        cpus_per_task=lambda w: THREADS[w.name],
    conda:
        "../envs/aggloforce.yaml"
    shell:
        # the solver writes {params.part} and its checkpoint {params.part}.ckpt.npz, neither of
        # them an output: a job stopped early (--stop-after-steps, or killed) leaves both, and the
        # rerun resumes from them; only a complete run is moved to {output}
        "python -m solver run {input.case} --out {params.part} --threads {threads} --resume{params.stop} > {log} 2>&1"
        # (a run stopped by --stop-after-steps exits 0 with status "interrupted": not done)
        " && python -c \"import sys, xarray; s = xarray.open_dataset(sys.argv[1]).attrs.get('status');"
        " sys.exit(0 if s == 'complete' else f'{{sys.argv[1]}}: status {{s}}; rerun to resume')\" {params.part}"
        " >> {log} 2>&1 && mv {params.part} {output}"
