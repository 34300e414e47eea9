# @package _global_
# The appendix's budget (paper) with the official envs' mass rule (issue 46's ablation cell d): the mass
# confounder scales body_mass only. See algo_budget/mb_paper_body_mass.yaml.
budget: paper_body_mass
