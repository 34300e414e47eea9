# @package _global_
# Seconds, for tests: it checks that everything runs, not that anything learns.
env:
  episode_len: 20
algo:
  rollout_len: 20
  total_frames: 160
  epochs: 2
  minibatches: 2
  eval_every: 80
  eval_train_settings: 1
  eval_test_settings: 2
pretrain:
  episodes: 4
  epochs: 1
  batch_size: 16
  num_negatives: 3
  episodes_per_setting: 1
