# @package _global_
# budget=paper with the official code's optimisation, nothing else (docs/recipes.md, "budget=official"):
# Adam 1e-3 (run_scripts/run_domino.py --lr), batches of 256 (--sample_batch_size), and the per-layer
# L2 of its dense layers (weight_decays, context_weight_decays). The env steps, the model and the planner
# stay the appendix's.
defaults:
  - mb_paper
  - _self_

algo:
  lr: 1.0e-3
  batch_size: 256
  dynamics_weight_decays: [2.5e-5, 5.0e-5, 7.5e-5, 7.5e-5, 1.0e-4]
  encoder_weight_decays: [2.5e-5, 5.0e-5, 7.5e-5]
