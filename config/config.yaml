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
  time: {spinup: 10, stats: 40}
  sampling: {every: 0.05}         # snapshot: end of the run unless sampling.snapshots is given
  precision: float32
  mach_cap: 0.15                  # local peaks near moving spheres: 0.098 at 660 steps (preview), ~0.13 expected
                                  # at 500 (0.061 in the empty duct; docs/performance-coupling.md)
  ibm: {n_iter: 1}               # one multi-direct pass with warm start (docs/speed-vs-error.md)
  interactions: {prefactor: classical}
  seed: 1

# Independent runs of every point (seeds profile.seed .. profile.seed + replicas - 1; replica 1 keeps
# the point's name, replica k > 1 is <point>_r<k>): every interval of the tables comes from them
# (Student t, replicas - 1 degrees of freedom). One run of 40/gamma_w holds only 1-4 batches of
# 8 integral times of F_n*, too few for an interval that holds its coverage (tests/test_coverage.py),
# so a point of one run gets no interval and its comparisons read "untestable".
replicas: 1
# The points that run more replicas: the shape comparison at phi = 0.062 in the uniform channel,
# and the doublets' contraction pair at phi = 0.062 (35 runs in all). Measured on 2026-12-25: about
# 3.5 h on the 2 cores, more than a session, which ends everything that still runs; it keeps
# untracked files that git does not ignore, so the study runs over sessions in a clone whose
# results/ is not ignored (docs/notes/2026-12-24-study-rerun.md); config/phi0.062.yaml runs the 17
# at phi = 0.062 in 1 h 21 min.
replicas_at:
  - replicas: 3
    points: [[doublet, 0.062, 0.0], [triplet, 0.062, 0.0], [quadruplet, 0.062, 0.0],
             [doublet, 0.062, 0.3]]

# Per axis value, deep-merged into the profile (in axis order); may also set `threads`.
# Example: overrides: {phi: {0.031: {time: {stats: 60}}}}
overrides: {}

threads: 1                        # numba threads (and cpus_per_task) of each solver job: on 2 cores two
                                  # one-thread jobs at a time (the IBM gains only 1.4-1.5x from a second
                                  # thread, docs/performance-coupling.md)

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
