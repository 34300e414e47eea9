# @package _global_
# budget=paper with the official envs' mass rule, nothing else (_official_mass.yaml): the mass confounder
# scales body_mass and leaves the inertia, on the MuJoCo envs.
defaults:
  - mb_paper
  - _official_mass
  - _self_
