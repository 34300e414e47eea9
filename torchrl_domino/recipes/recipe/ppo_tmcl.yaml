# @package _global_
# PPO+T-MCL (Sec. 4.3, App. D.2): the T-MCL encoder, pre-trained on random episodes of the train settings
# and frozen, conditions PPO. Pick the env beside it (encoder=<run_dir> uses a model-based run's):
#   python -m torchrl_domino.train recipe=ppo_tmcl env=cartpole_swingup_f_l
defaults:
  - override /loss: tmcl
  - override /encoder: set
  - override /algo: ppo
  - override /budget: paper
