# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm >= 2.8, the `slurm` extra):
#   pip install -e '.[slurm]'
#   snakemake --profile profiles/slurm [--configfile config/paper.yaml]
# Run as it is on a one-node SLURM 22.05 (scripts/slurm_local.sh; tests/workflow/test_slurm.py,
# `python -m pytest -m slurm`). Each solver job asks for cpus_per_task = threads, mem_mb and runtime
# (minutes) that workflow/rules/common.smk computes from `python -m solver units CASE --json` at DAG
# build; the localrules (case files, tables) run where snakemake runs.
# Job states (and a failed job's reason) come from `sacct`, the plugin's default wherever sacct is
# installed: a cluster with accounting (slurmdbd). Without accounting, add `slurm-status-command: squeue`.
executor: slurm
jobs: 30                       # solver jobs queued at once
latency-wait: 60               # shared file systems can be slow to show a finished netCDF
retries: 1                     # a job killed at its time limit resumes from its checkpoint
rerun-incomplete: true
printshellcmds: true
# A site's account and partition: set them here, or per run with
#   --default-resources slurm_account=myproject slurm_partition=compute
# (a command line's --default-resources replaces the whole default-resources mapping below, and
# its --set-resources the whole set-resources one: give mem_mb and runtime again there). Left empty:
#   slurm_partition "": the plugin submits to the default partition, the one `sinfo` marks with '*'
#     (`local` on scripts/slurm_local.sh's cluster); a cluster without a default needs one named;
#   slurm_account "": the plugin tries to guess one from sacct (2.8.0's guess fails: "sacct: invalid
#     option -- '1'", a warning) and submits without -A, so SLURM charges the user's default account;
#     a cluster that enforces accounts and has no default for the user needs one named.
default-resources:
  slurm_account: ""            # e.g. "myproject"
  slurm_partition: ""          # e.g. "compute"
  mem_mb: 2000
  runtime: 30
set-resources:
  warmup:
    runtime: 60                # compiling every kernel from cold
    mem_mb: 4000
  case_file:
    runtime: 5
