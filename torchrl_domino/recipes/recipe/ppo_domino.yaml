# @package _global_
# PPO+DOMINO (Sec. 4.3, App. D.2): the DOMINO encoder, pre-trained on random episodes of the train settings
# and frozen, conditions PPO. Pick the env beside it (encoder=<run_dir> uses a model-based run's):
#   python -m torchrl_domino.train recipe=ppo_domino env=cartpole_swingup_f_l
defaults:
  - override /loss: domino
  - override /encoder: set
  - override /algo: ppo
  - override /budget: paper
