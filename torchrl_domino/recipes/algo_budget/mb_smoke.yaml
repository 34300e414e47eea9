# @package _global_
# Seconds, for tests: it checks that everything runs, not that anything learns.
env:
  episode_len: 20
algo:
  iterations: 3
  trajectories_per_iteration: 2
  epochs: 1
  batch_size: 16
  lr: 1.0e-3
  num_negatives: 3
  episodes_per_setting: 1  # two trajectories per iteration: two settings, one episode each
  eval_train_settings: 1
  eval_test_settings: 2
  prediction_horizon: 3
  collect_chunk: 10
planner:
  horizon: 5
  population: 16
  num_elites: 4
  iterations: 2
  # float32 even where bf16 is native: at these tiny sizes bf16's conversions cost more than its matmuls
  # save (12 smoke runs of tests/test_train.py: 26 s in float32, 42 s in bf16, AVX-512 + bf16 machine,
  # 2026-12-21; docs/performance.md)
  compute_dtype: float32
