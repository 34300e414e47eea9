# @package _global_
# The official code's model: a probabilistic ensemble of 5 members (run_domino.py --ensemble_size),
# planned with trajectory sampling, particle r through member r mod E. Its 20 particles (--n_particles)
# cost 4x these 5 (one per member) and do not fit 2 CPU cores; `planner.num_particles=20` runs them.
# The planner is the cut that makes it affordable: iCEM with white noise at 100 x 3 (10 elites), which
# held CEM 200 x 5's return on the HalfCheetah models at a quarter of the model evaluations
# (docs/performance.md, "iCEM: return per model evaluation"). An ingredient of the ablation cells.
dynamics:
  ensemble_size: 5
planner:
  num_particles: 5
  optimizer: icem
  noise_beta: 0.0
  population: 100
  num_elites: 10
  iterations: 3
