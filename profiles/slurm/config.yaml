# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm):
#   pip install -e '.[slurm]'
#   snakemake --profile profiles/slurm [--configfile config/paper.yaml]
# Each solver job asks for cpus_per_task = threads, mem_mb and runtime (minutes) that
# workflow/rules/common.smk computes from `python -m solver units CASE --json` at DAG build.
# Set the account and partition of your site below (or with --default-resources on the command line).
executor: slurm
jobs: 30                       # solver jobs queued at once
latency-wait: 60               # shared file systems can be slow to show a finished netCDF
retries: 1                     # a job killed at its time limit resumes from its checkpoint
rerun-incomplete: true
printshellcmds: true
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
