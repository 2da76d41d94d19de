# The breakage study with finite-strength bonds: `snakemake --cores 2 breakage`.
# Read by workflow/rules/breakage.smk (a target, like resolution; not a --configfile): one case per
# point x strength of its agglomerate, named like brk_quadruplet_phi0.062_h0.3_t22.39 (t: the
# tensile strength), with `bonds: {tensile: <strength>}`; the other strengths (compressive,
# tangential, moment) stay at the solver's default, unbreakable. Bonds are active in the
# statistics window only. Beside each case the measured rate is compared with the first-passage
# outlook of the default study's unbreakable run of the same point (results/runs/<point>.nc, from
# config/config.yaml: run by this target if missing). Results: docs/breakage.md (generated) with
# docs/data/breakage.csv and docs/figures/breakage/.
points:                           # [agglomerate, phi, h_over_H]: each in the uniform channel and at h/H = 0.3
  - [quadruplet, 0.062, 0.0]
  - [quadruplet, 0.062, 0.3]
  - [doublet, 0.062, 0.0]
  - [doublet, 0.062, 0.3]
mode: tensile                     # the finite strength of every case (bonds.<mode>)
# Strengths in mu gamma_w a^2 (the unit of F_n*), per agglomerate: the thresholds of the default
# study's outlook (docs/data/default-study/breakage.csv, phi = 0.062, h/H = 0 and 0.3) at which the
# first-passage rate per agglomerate per 1/gamma_w is about 0.1, 0.01 and 0.001. Quadruplets:
# 0.11-0.21 at 10, 0.011 at 22.39, 0.0004-0.0013 at 39.81. Doublets: 0.0095-0.010 at 11.22,
# 0.0009-0.0011 at 19.95; their rate of 0.1 lies below the smallest threshold of the outlook table
# (10, where it is 0.013-0.015), so 6.31 (= 10^(16/20), on the solver's threshold grid) is a guess
# from the slope of the table, to be checked against the measured outlook (the `outlook_rate`
# column of docs/data/breakage.csv: the recorded first passages go down to F_n* = 1).
strengths:
  quadruplet: [10.0, 22.39, 39.81]
  doublet: [6.31, 11.22, 19.95]
# The default study's profile (config/config.yaml `profile`), stated whole here, except for the
# durations: 10/gamma_w of statistics instead of 40, for cost. A default-study case at phi = 0.062
# took 490-600 s of one-thread solver time for 10 + 40/gamma_w (docs/data/default-study/summary.csv),
# so the 12 cases take about 12 x 0.4 x 520 s = 0.7 h of one-thread jobs (about 21 min on 2 cores)
# instead of 1.7 h; this session's 2 cores were shared with the default study's rerun. In 10/gamma_w
# about 0.6 quadruplets (of 59) and 1.2 doublets (of 118) break at a rate of 0.001 per parent per
# 1/gamma_w, 6 and 12 at 0.01, and 63 % of them (1 - exp(-1)) at 0.1; the interval of the measured
# rate says what that resolves. The same seed as the default study: the same start, so until a
# first bond fails a case follows the unbreakable run.
profile:
  resolution: {a: 3, steps_per_shear_time: 500}
  initial_flow: developed
  time: {spinup: 10, stats: 10}
  sampling: {every: 0.05}
  precision: float32
  mach_cap: 0.15
  ibm: {n_iter: 1}
  interactions: {prefactor: classical}
  seed: 1
threads: 1                        # two one-thread jobs at a time on 2 cores, as the default study
