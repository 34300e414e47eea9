# @package _global_
# A reduced budget for 2 CPU cores: a few minutes on Pendulum (docs/results.md has the timings).
# Fewer and shorter planning rounds, fewer iterations and epochs, a larger learning rate to match.
algo:
  iterations: 4
  trajectories_per_iteration: 4
  epochs: 20
  lr: 1.0e-3
  eval_train_settings: 4
planner:
  horizon: 15
  population: 100
  num_elites: 20
  iterations: 3
