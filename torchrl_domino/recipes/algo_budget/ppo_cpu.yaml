# @package _global_
# A reduced model-free budget for 2 CPU cores: 100k steps, a shorter encoder pre-training.
algo:
  total_frames: 100000
  eval_every: 20000
  eval_train_settings: 2
pretrain:
  episodes: 10
  epochs: 20
