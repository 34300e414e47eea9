# @package _global_
# The ceiling of PPO on a context: the policy and critic see the true confounders (scaled to the train
# range), nothing pre-trained. `ppo_none` is the floor:
#   python -m torchrl_domino.train recipe=ppo_oracle env=cartpole_swingup_f_l
defaults:
  - override /loss: oracle
  - override /encoder: oracle
  - override /algo: ppo
  - override /budget: paper
