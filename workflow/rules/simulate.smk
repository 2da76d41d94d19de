rule warmup:
    # compile (and cache) the numba kernels once, before parallel solver jobs use them
    output:
        touch("results/.kernels_compiled"),
    log:
        "results/logs/warmup.log",
    shell:
        "python -m solver bench --grid 8x8x8 --steps 1 --repeats 1 --threads 1 > {log} 2>&1"


rule run_case:
    input:
        case=case_file,
        compiled="results/.kernels_compiled",
    output:
        "results/{case}.nc",
    log:
        "results/logs/{case}.log",
    benchmark:
        "results/benchmarks/{case}.tsv"
    threads: config["threads_per_case"]
    shell:
        # the checkpoint (results/{wildcards.case}.nc.ckpt.npz) is not an output: a rerun resumes
        "python -m solver run {input.case} --out {output} --threads {threads} --resume > {log} 2>&1"
