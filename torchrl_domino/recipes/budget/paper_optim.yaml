# @package _global_
# The appendix's budget (paper) with the official code's optimisation (issue 46's ablation cell a):
# Adam 1e-3, batches of 256, per-layer weight decay. See algo_budget/mb_paper_optim.yaml.
budget: paper_optim
