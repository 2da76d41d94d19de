# The speed-against-error study (`snakemake --cores 2 speed_vs_error`; the full variant:
# `--config speed_vs_error_variant=full`). Per problem: the base knobs and, per knob, the values
# tried one at a time with the rest at the base (solver/validation/runner.py lists the problems
# and knobs). steps_per_shear_time is given at a = 3 and scaled with a (660 at a = 3 is the
# seed's 1320 at a = 6); the couette scene's calibrated range starts just above 650 at a = 3.
# Errors: against the analytic or published value, the finest run (ridge) or the base run
# (multiphase: differences in units of the base's standard deviation of F_n*).
variant: quick
variants:
  quick:
    duct: {base: {a: 3}, vary: {a: [4, 6], precision: [float32]}}
    ridge: {base: {a: 2}, vary: {a: [3, 4]}}
    sc_drag: {base: {a: 3}, vary: {a: [4, 6], precision: [float32], n_iter: [1, 2]}}
    doublet_shear: {base: {a: 3}, vary: {a: [4], steps_per_shear_time: [500, 400], precision: [float32], n_iter: [1, 2], inner: [rigid]}}
    approach: {base: {a: 3}, vary: {prefactor: [none, seed, calibrated], a: [4]}}
    multiphase: {base: {a: 3}, vary: {seed: [2], n_iter: [1], steps_per_shear_time: [500], prefactor: [seed, calibrated], inner: [rigid]}}
  full:
    duct: {base: {a: 3}, vary: {a: [4, 6, 8], precision: [float32]}}
    ridge: {base: {a: 3}, vary: {a: [4, 6, 8]}}
    sc_drag: {base: {a: 3}, vary: {a: [4, 6, 8], precision: [float32], n_iter: [1, 2]}}
    doublet_shear: {base: {a: 3}, vary: {a: [4, 6, 8], steps_per_shear_time: [500, 400], precision: [float32], n_iter: [1, 2], inner: [rigid]}}
    approach: {base: {a: 3}, vary: {prefactor: [none, seed, calibrated], a: [4, 6]}}
    multiphase: {base: {a: 3, stats: 20}, vary: {seed: [2, 3], n_iter: [1, 2], steps_per_shear_time: [500], precision: [float64], prefactor: [seed, calibrated], a: [4], inner: [rigid]}}
