# Default reproduction: which cases `snakemake --cores 2` runs. Each entry names a case YAML under
# config/cases/ (the case schema is solver/data/case.schema.yaml). Add a case by adding a file
# there and its name here.
cases:
  - single_phase_uniform
  - single_phase_h0.2
  - single_phase_h0.3
threads_per_case: 2
