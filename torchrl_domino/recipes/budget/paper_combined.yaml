# @package _global_
# The appendix's budget (paper) with ablation cells a, b and d of issue 46 together: the official
# optimisation, ensemble with particles and mass rule. See algo_budget/mb_paper_combined.yaml.
budget: paper_combined
