# @package _global_
# Model-based T-MCL with the paper's hyperparameters (App. D.1): 10 iterations x 10 trajectories x
# 200 steps, 50 epochs, Adam 1e-4, CEM with 200 candidates and horizon 30. Pick the env beside it:
#   python -m torchrl_domino.train recipe=mb_tmcl env=halfcheetah_m_d
defaults:
  - override /loss: tmcl
  - override /algo: mb
  - override /planner: cem
  - override /budget: paper
