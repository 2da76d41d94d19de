# Preview of the default study: the default profile (a = 3, 500 steps per 1/gamma_w, one forcing pass, from the
# developed flow) with short durations (2 + 4 shear times) and two one-thread jobs at a time, to draw
# every figure and table in about 20 minutes on 2 cores. Not the default: `snakemake --cores 2
# --configfile config/preview.yaml`. An overlay on config/config.yaml (as every --configfile); it
# states every profile key it depends on.
# The default study: `snakemake --cores 2` runs one solver job per point of the axes below and
# draws Figures 2-6, the tables and the breakage outlook from their netCDF. The workflow schema
# is workflow/schemas/config.schema.yaml; the keys under `profile` are case keys
# (solver/data/case.schema.yaml) and are validated by the solver when the DAG is built.
study:
  agglomerate: [doublet, triplet, quadruplet]
  phi: [0.031, 0.062, 0.093]
  h_over_H: [0.0, 0.2, 0.3]

# Every case of the study: resolution, durations and output. The one place for these numbers.
profile:
  resolution: {a: 3, steps_per_shear_time: 500}   # speed against error: docs/speed-vs-error.md
  initial_flow: developed
  time: {spinup: 2, stats: 4}
  sampling: {every: 0.05}         # snapshot: end of the run unless sampling.snapshots is given
  precision: float32
  mach_cap: 0.15
  ibm: {n_iter: 1}               # one multi-direct pass with warm start (docs/speed-vs-error.md)
  interactions: {prefactor: classical}
  seed: 1

# Per axis value, deep-merged into the profile (in axis order); may also set `threads`.
# Example: overrides: {phi: {0.031: {time: {stats: 60}}}}
overrides: {}

replicas: 1                       # one run per point: no intervals (the tables say so)
replicas_at: []                   # none with more
threads: 1                        # numba threads (and cpus_per_task) of each solver job

# Extra single cases, files <case_dir>/<name>.yaml, run besides the study (single-phase ones get
# results/tables/summary_single_phase.csv), e.g. cases: [single_phase_uniform, single_phase_h0.2]
cases: []
case_dir: config/cases

# Which study point feeds which panel: [agglomerate, phi, h_over_H].
figures:
  fig5_phi: [[quadruplet, 0.093, 0.0], [quadruplet, 0.062, 0.0], [quadruplet, 0.031, 0.0]]
  fig5_geometry: [[quadruplet, 0.062, 0.0], [quadruplet, 0.062, 0.2], [quadruplet, 0.062, 0.3]]
  fig5_shape: [[doublet, 0.062, 0.0], [triplet, 0.062, 0.0], [quadruplet, 0.062, 0.0]]
  flow_uniform: [quadruplet, 0.093, 0.0]
  flow_contracted: [[quadruplet, 0.062, 0.2], [quadruplet, 0.062, 0.3]]

# Breakage outlook: threshold ranges of |F_n*| (units mu gamma_w a^2) read from first_passage_*.
breakage:
  tensile: [10, 100]
  compressive: [10, 100]

# Testing: stop each solver job after this many steps (leaves its checkpoint; the job fails as
# incomplete and a rerun without the flag resumes). null: run to the end. The flag is a rule param:
# where complete results exist, add --rerun-triggers mtime so that they are not rerun.
stop_after_steps: null
