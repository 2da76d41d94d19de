# Smoke workflow: the whole DAG (all 27 study points, so every figure panel exists) on tiny grids:
#   snakemake --cores 2 --configfile config/smoke.yaml --directory /tmp/smoke
# An overlay on config/config.yaml (as every --configfile): it states every profile key it
# depends on, so it gives the same cases from the repository root and from any --directory.
# a = 3 at a/H = 0.15 gives H = 20, L = 40 (at least one agglomerate at every phi of the axes);
# 70 steps per 1/gamma_w (nu = 0.85, inside the IBM calibration) with the Mach cap raised to 0.2
# (expected 0.15); 0.3 + 0.6 shear times. Needs no results of the default run.
study:
  agglomerate: [doublet, triplet, quadruplet]
  phi: [0.031, 0.062, 0.093]
  h_over_H: [0.0, 0.2, 0.3]
profile:
  a_over_H: 0.15
  mach_cap: 0.2
  resolution: {a: 3, steps_per_shear_time: 70}
  initial_flow: developed
  time: {spinup: 0.3, stats: 0.6}
  sampling: {every: 0.1}
  precision: float32
  ibm: {n_iter: 3}               # three passes: the impulsive start on this coarse grid needs them (Mach cap)
  interactions: {prefactor: classical}
  seed: 1
  checkpoint: {wall_interval: 1}
replicas: 1                       # one run per point (the tables say so)
replicas_at: []                   # none with more
threads: 1
cases:
  - smoke_uniform
  - smoke_h0.3
case_dir: config/smoke
