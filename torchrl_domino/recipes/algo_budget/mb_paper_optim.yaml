# @package _global_
# budget=paper with the official code's optimisation, nothing else (_official_optim.yaml): Adam 1e-3,
# batches of 256 and per-layer L2. The env steps, the model and the planner stay the appendix's.
defaults:
  - mb_paper
  - _official_optim
  - _self_
