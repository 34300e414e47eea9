# @package _global_
# The official code's optimisation (docs/recipes.md, "budget=official"): Adam 1e-3 (run_scripts/
# run_domino.py --lr), batches of 256 (--sample_batch_size) and the per-layer L2 of its dense layers
# (weight_decays, context_weight_decays). An ingredient of the ablation cells, not a budget.
algo:
  lr: 1.0e-3
  batch_size: 256
  dynamics_weight_decays: [2.5e-5, 5.0e-5, 7.5e-5, 7.5e-5, 1.0e-4]
  encoder_weight_decays: [2.5e-5, 5.0e-5, 7.5e-5]
