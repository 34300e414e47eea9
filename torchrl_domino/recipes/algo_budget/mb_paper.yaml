# @package _global_
# The paper's budget (App. D.1): 10 iterations x 10 trajectories x 200 steps, 50 epochs, Adam 1e-4,
# CEM with 200 candidates over a horizon of 30. Planning runs in bfloat16 (1.4x float32's actions/s
# here; docs/performance.md, and the tolerance test in tests/test_planner.py); `planner.compute_dtype=null`
# is float32. With encoder=mlp, add `algo.compute_dtype=bfloat16` (1.7x the update's steps/s); the
# default set encoder gains nothing from it.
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
  compute_dtype: bfloat16
