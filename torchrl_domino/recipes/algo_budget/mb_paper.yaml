# @package _global_
# The paper's budget (App. D.1): 10 iterations x 10 trajectories x 200 steps, 50 epochs, Adam 1e-4,
# CEM with 200 candidates over a horizon of 30. Planning and the update run in bfloat16 (the paper's
# sizes in float32 take over an hour on 2 cores; docs/performance.md has both, and the tolerance
# tests); `algo.compute_dtype=null planner.compute_dtype=null` is float32 throughout.
algo:
  iterations: 10
  trajectories_per_iteration: 10
  epochs: 50
  lr: 1.0e-4
  compute_dtype: bfloat16
planner:
  horizon: 30
  population: 200
  num_elites: 50
  iterations: 5
  compute_dtype: bfloat16
