# @package _global_
# Plain PPO (App. D.2), no context:
#   python -m torchrl_domino.train recipe=ppo_none env=pendulum_m_l
defaults:
  - override /encoder: none
  - override /algo: ppo
  - override /budget: paper
