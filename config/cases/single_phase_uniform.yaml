# Single-phase flow through the seed's channel at the paper's resolution (a = 6: H = 120, L = 240,
# 1320 steps per 1/gamma_w), started from the analytic duct profile and run for 5/gamma_w.
agglomerate: none
h_over_H: 0.0
initial_flow: developed
time: {spinup: 0, stats: 5}
sampling: {every: 0.1, snapshots: [5.0]}
