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
num_particles: null    # null: 1, or 20 for an ensemble; particle r runs through member r mod E only
particle_noise: true   # particles sample their member's Gaussian (trajectory sampling); false: its mean
optimizer: cem         # cem (the paper's) | icem (planner=icem: Pinneri et al. 2020)
noise_beta: 2.0        # iCEM only: colored-noise exponent beta (0: white)
keep_elite_frac: 0.3   # iCEM only: fraction of elites carried into the next iteration and call
population_decay: 1.25 # iCEM only: population at iteration i = max(population / decay^i, 2 * num_elites)
keep_best: true        # iCEM only: act on the best sequence seen (false: the final mean)
adaptive: true         # pick the head with the lowest error over the recent history (T-MCL)
adaptive_window: null  # null: the whole history
compute_dtype: auto    # bf16 where the device runs it natively (AVX512-BF16, AMX, CUDA), else float32;
                       # bfloat16 / float32 force one (torchrl_domino.utils.compute_dtype, docs/performance.md)
