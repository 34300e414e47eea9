# @package _global_
# The ceiling: model-based training and planning with the true confounders as the context (at the
# dynamics' input, three multiple-choice heads, as DOMINO's context enters), the paper's budget. `none`
# is the floor:
#   python -m torchrl_domino.train recipe=mb_oracle env=halfcheetah_m_d
defaults:
  - override /loss: oracle
  - override /encoder: oracle
  - override /algo: mb
  - override /planner: cem
  - override /budget: paper
