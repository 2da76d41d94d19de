agglomerate: none
h_over_H: 0.0
resolution: {a: 1.2, steps_per_shear_time: 400}
initial_flow: developed
time: {spinup: 0.5, stats: 1.0}
sampling: {every: 0.25, snapshots: [1.5]}
precision: float64
