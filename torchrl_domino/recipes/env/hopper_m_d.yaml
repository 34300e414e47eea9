# Hopper-m-d-v0: see docs/envs.md for its confounders and train/test sets.
defaults:
  - _base
  - _self_

env_id: domino_envs/Hopper-m-d-v0
