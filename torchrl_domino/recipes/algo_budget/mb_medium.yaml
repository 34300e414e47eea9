# @package _global_
# A medium budget for 2 CPU cores (docs/results.md has the timings): 5 iterations x 6 trajectories of
# 200 steps, 20 epochs with Adam 1e-3, CEM over a horizon of 20 (compute_dtype: auto), and 4 train settings
# evaluated beside all the test settings.
algo:
  iterations: 5
  trajectories_per_iteration: 6
  epochs: 20
  lr: 1.0e-3
  eval_train_settings: 4
  interim_eval_train_settings: null  # every iteration evaluates the same settings
  interim_eval_test_settings: null
planner:
  horizon: 20
  population: 100
  num_elites: 20
  iterations: 3
