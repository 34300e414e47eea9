# @package _global_
# A reduced budget for 2 CPU cores: minutes on Pendulum-m-l (the default set encoder, alone: 2 min 20 s on
# an AVX-512 + bf16 CPU, 4 min with AVX2 only; README.md, docs/performance.md).
# Fewer iterations, trajectories and epochs (with a larger learning rate to match), shorter and smaller
# CEM rounds (in the planner's compute_dtype: auto), and two train settings evaluated beside all the test
# settings.
algo:
  iterations: 3
  trajectories_per_iteration: 4
  epochs: 20
  lr: 1.0e-3
  eval_train_settings: 2
  interim_eval_train_settings: null  # every iteration evaluates the same settings
  interim_eval_test_settings: null
planner:
  horizon: 15
  population: 100
  num_elites: 20
  iterations: 3
