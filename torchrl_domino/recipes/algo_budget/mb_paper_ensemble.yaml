# @package _global_
# budget=paper with the official code's model, nothing else (_official_ensemble.yaml): 5 members planned
# with 5 particles, one per member, by white-noise iCEM 100 x 3 so that the cell fits 2 CPU cores.
defaults:
  - mb_paper
  - _official_ensemble
  - _self_
