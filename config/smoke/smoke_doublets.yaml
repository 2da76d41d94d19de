# tiny particle-laden channel: 7 doublets, a = 3 (a/H = 0.1), contraction h/H = 0.2
agglomerate: doublet
phi: 0.03
a_over_H: 0.1
h_over_H: 0.2
resolution: {a: 3, steps_per_shear_time: 160}
initial_flow: developed
time: {spinup: 0.5, stats: 1.0}
sampling: {every: 0.1, snapshots: [1.5]}
precision: float32
