# @package _global_
# budget=paper with the official code's model, nothing else (_official_ensemble.yaml): 5 members planned
# with 5 particles, one per member; fewer interim evaluations so that the cell fits 2 CPU cores.
defaults:
  - mb_paper
  - _official_ensemble
  - _self_
