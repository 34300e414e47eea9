# @package _global_
# The official code's model: a probabilistic ensemble of 5 members (run_domino.py --ensemble_size),
# planned with trajectory sampling, particle r through member r mod E, by the same CEM 200 x 5. Its 20
# particles (--n_particles) cost 4x these 5 (one per member): `planner.num_particles=20` runs them.
# No cheaper optimiser holds CEM's return on the HalfCheetah models (docs/performance.md, "iCEM: return
# per model evaluation": white-noise iCEM 100 x 3 and CEM 100 x 5 lose 37 % and 17 % on no context's),
# so the cells pay for the planner and cut the interim evaluations instead (algo.interim_eval_*: 1 train
# + 2 test settings, the last evaluation unchanged). An ingredient of the ablation cells, not a budget.
dynamics:
  ensemble_size: 5
planner:
  num_particles: 5
algo:
  interim_eval_train_settings: 1
  interim_eval_test_settings: 2
