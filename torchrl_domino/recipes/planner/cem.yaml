# CEM model-predictive control with adaptive head selection (Sec. 4.3, App. D.1, D.4).
defaults:
  - _schema
  - _self_

_target_: torchrl_domino.planners.ContextCEMPlanner
_partial_: true
horizon: 30            # planning horizon (App. D.1)
population: 200        # candidate action sequences (App. D.1)
num_elites: 50
iterations: 5
momentum: 0.1
init_var: 0.25
num_particles: null    # null: 1, or 20 for an ensemble
adaptive: true         # pick the head with the lowest error over the recent history (T-MCL)
adaptive_window: null  # null: the whole history
compute_dtype: auto    # bf16 where the device runs it natively (AVX512-BF16, AMX, CUDA), else float32;
                       # bfloat16 / float32 force one (torchrl_domino.compute_dtype, docs/performance.md)
