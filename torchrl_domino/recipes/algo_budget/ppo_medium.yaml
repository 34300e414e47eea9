# @package _global_
# A medium model-free budget for 2 CPU cores: 250k steps and a longer encoder pre-training than cpu
# (not yet timed; the model-based medium budget is the one measured in docs/results.md).
algo:
  total_frames: 250000
  eval_every: 25000
  eval_train_settings: 4
pretrain:
  episodes: 20
  epochs: 30
