# @package _global_
# budget=paper's 20,000 env steps as 10 iterations x 2 episodes of 1000 steps (the official episode
# length on HalfCheetah, domino/envs/config.py max_path_length) instead of 10 x 10 x 200: each episode
# reaches the speeds a 1000-step run reaches, and the model is trained on them. Two episodes of one
# setting per iteration (episodes_per_setting 2): InfoNCE's presets need two settings, so they take
# algo.trajectories_per_iteration=4 algo.iterations=5 instead (the same steps). Evaluation plays the
# first 200 steps of an episode, as budget=paper does, so the returns compare.
defaults:
  - mb_paper
  - _self_

algo:
  trajectories_per_iteration: 2
  eval_episode_len: 200
env:
  episode_len: 1000
