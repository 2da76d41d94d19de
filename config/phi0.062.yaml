# The default study at phi = 0.062 only: `snakemake --cores 2 --configfile config/phi0.062.yaml`
# (then `results_doc` with the same --configfile). An overlay deep-merged over config/config.yaml:
# the same profile and the same replicas_at (every point with more replicas sits at phi = 0.062),
# so 9 points, 4 of them with 3 replicas: 17 solver runs. The part of the default study that fits
# one 3-hour session of this project's 2-core machine (2026-12-25, commit c3e804b: 567-780 s per
# run, two one-thread jobs at a time, 10 909 s of jobs; 15 of the runs in 1 h 21 min of wall time);
# the whole study (35 runs) needs about 3.5 h there, more than a session.
# It holds the shape comparison in the uniform channel and the doublets' contraction pair with
# intervals; the phi trends are untestable with one phi.
study:
  phi: [0.062]
figures:                          # the panels of config/config.yaml at other phi, moved to 0.062
  fig5_phi: [[quadruplet, 0.062, 0.0]]
  flow_uniform: [quadruplet, 0.062, 0.0]
