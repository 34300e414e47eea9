# @package _global_
# The official ingredients that fit 2 CPU cores, together (issue 46's combined cell): the optimisation of
# paper_optim (a), the ensemble with particles of paper_ensemble (b, with its fewer interim evaluations)
# and the mass rule of paper_body_mass (d). The appendix's 200-step episodes and 20,000 env steps stay:
# (c) alone put both contexts below zero.
defaults:
  - mb_paper
  - _official_optim
  - _official_ensemble
  - _official_mass
  - _self_
