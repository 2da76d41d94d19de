# CI smoke workflow: the same rules on tiny cases (a few seconds each).
cases:
  - smoke_uniform
  - smoke_h0.3
  - smoke_doublets
case_dir: config/smoke
threads_per_case: 1
