# The seed's findings at three sphere radii: `snakemake --cores 2 resolution`.
# Read by workflow/rules/resolution.smk (a target, like speed_vs_error; not a --configfile): the
# points of each radius (all of them, except where only_at names fewer) with `replicas` runs each,
# all with the same durations in shear times and the same profile, which is stated here whole (it
# does not come from config/config.yaml; it is the default study's, so at a = 3 the study's runs of
# the same seed are read instead of run again). The steps per 1/gamma_w scale
# with a from `steps_per_shear_time_at_a3`, which keeps the Mach number of a = 3 (500 at a = 3:
# the default profile; 667 at a = 4; 1000 at a = 6, against the seed's 1320). Results:
# results/resolution/, docs/resolution.md (generated) with its CSV and figures.
points:                           # [agglomerate, phi, h_over_H]: each in the uniform channel and at h/H = 0.3
  - [quadruplet, 0.062, 0.0]
  - [quadruplet, 0.062, 0.3]
  - [doublet, 0.031, 0.0]
  - [doublet, 0.031, 0.3]
radii: [3, 4, 6]
# a = 4 and 6 (0.3 and 1 x the seed's nodes; a case at a = 6 costs ~20-30 ms a step on 2 threads):
# the doublets' contraction pair only, where the a = 3 study resolves the narrowing of the body,
# and its tail-event rates; three replicas of each point at each radius, so that every radius
# gives intervals (measured 2026-12-25: one run at a = 6 about 35 min on the 2 threads, so 6 x 35 min;
# at a = 3 the study's own runs where the resolved case and seed are the same, the others run here)
only_at:
  4: [[doublet, 0.031, 0.0], [doublet, 0.031, 0.3]]
  6: [[doublet, 0.031, 0.0], [doublet, 0.031, 0.3]]
replicas: 3
steps_per_shear_time_at_a3: 500
profile:
  initial_flow: developed
  time: {spinup: 10, stats: 40}
  sampling: {every: 0.05}
  precision: float32
  mach_cap: 0.15
  ibm: {n_iter: 1}
  interactions: {prefactor: classical}
  seed: 1
threads: 2                        # one case at a time on 2 cores (a = 6 is 3.5 M nodes)
