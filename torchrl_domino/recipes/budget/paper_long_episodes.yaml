# @package _global_
# The appendix's budget (paper) in the official code's 1000-step episodes at the same env steps (issue
# 46's ablation cell c). See algo_budget/mb_paper_long_episodes.yaml.
budget: paper_long_episodes
