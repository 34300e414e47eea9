# @package _global_
# The paper's budget (App. D.1): 10 iterations x 10 trajectories x 200 steps, 50 epochs, Adam 1e-4,
# CEM with 200 candidates over a horizon of 30. Planning runs in the planner's compute_dtype: auto, bf16
# on a CPU with native bf16 (1.4x float32's actions/s on the AVX-512 machine; docs/performance.md, and the
# tolerance test in tests/test_planner.py), float32 elsewhere; `planner.compute_dtype=float32` forces it.
algo:
  iterations: 10
  trajectories_per_iteration: 10
  epochs: 50
  lr: 1.0e-4
planner:
  horizon: 30
  population: 200
  num_elites: 50
  iterations: 5
