# @package _global_
# The official code's configuration (run_scripts/run_domino.py, then domino/envs/config.py, which sets
# the episode length per env): 10 iterations x 20 rollouts of 1000 steps (500 on Hopper, CartPole and
# Pendulum), 50 epochs over the data in batches of 256 with Adam 1e-3 and per-layer L2, a probabilistic
# ensemble of 5 members x 3 heads planned with 20 particles, CEM with 200 candidates over a horizon of 30
# (50 elites, 5 iterations: domino/dynamics/core/utils.py), every test setting evaluated at every
# iteration. docs/recipes.md sets each value beside the appendix's, with its source; docs/performance.md
# prices it (about 200x budget=paper's planning per env step on 2 CPU cores).
defaults:
  - mb_paper_optim  # the appendix's sizes with the official lr 1e-3, batches of 256 and per-layer L2
  - _self_

algo:
  iterations: 10                    # config.py n_itr
  trajectories_per_iteration: 20    # run_domino.py num_rollouts (n_parallel 20)
  epochs: 50                        # --n_epochs
  eval_test_settings: null          # every test setting (config.py: 4 test ranges)
  interim_eval_train_settings: null # the official trainer tests at every iteration
  interim_eval_test_settings: null
env:
  episode_len: ${domino_official_episode_len:${env.env_id}}  # config.py max_path_length
  mass_scales: ${domino_official_mass_scales:${env.env_id}}  # half_cheetah_env.py etc.: body_mass only
dynamics:
  ensemble_size: 5                  # --ensemble_size (3 heads: --head_size, the presets' default)
planner:
  num_particles: 20                 # --n_particles
