# @package _global_
# The appendix's budget (paper) with the official code's ensemble and trajectory sampling (issue 46's
# ablation cell b), with fewer interim evaluations to fit the CPU. See algo_budget/mb_paper_ensemble.yaml.
budget: paper_ensemble
