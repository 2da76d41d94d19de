# The seed's resolution and durations: `snakemake --cores N --configfile config/paper.yaml`.
# An overlay on config/config.yaml (as every --configfile) that states every profile key it
# depends on, so it gives the same cases from any directory: a = 6 (H = 120, L = 240), 1320 time
# steps per 1/gamma_w, started from rest, 50/gamma_w spin-up and 150/gamma_w of statistics.
study:
  agglomerate: [doublet, triplet, quadruplet]
  phi: [0.031, 0.062, 0.093]
  h_over_H: [0.0, 0.2, 0.3]
profile:
  resolution: {a: 6, steps_per_shear_time: 1320}
  initial_flow: rest
  time: {spinup: 50, stats: 150}
  sampling: {every: 0.05}
  precision: float32
  mach_cap: 0.15                  # local peaks near moving spheres reach 0.098 at the seed's Mach number
                                  # (expected 0.046 in the empty duct; docs/performance-coupling.md)
  ibm: {n_iter: 1}               # one pass with warm start: drag, spin errors <= 0.6% at a = 6 (docs/performance-coupling.md)
  interactions: {prefactor: classical}
  seed: 1
replicas: 1                       # the seed's design: one run of each case
replicas_at: []
threads: 2
