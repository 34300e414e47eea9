# The root config of `python -m torchrl_domino.train`: model-based DOMINO on Pendulum-m-l with the
# paper's budget. Every group below can be swapped on the command line (`loss=mino budget=cpu`), every
# value overridden (`algo.epochs=20`), and `recipe=<name>` applies a named recipe (recipe/*.yaml).
# The groups and their options are documented in docs/recipes.md.
defaults:
  - _schema  # the root keys and their types (torchrl_domino/training/config/schema.py)
  - _self_
  - env: pendulum_m_l
  - encoder: set      # the per-transition, pooled g_phi (docs/components.md); encoder=mlp is the paper's
  - dynamics: mlp
  - loss: domino
  - planner: cem
  - algo: mb
  - logger: wandb_offline
  - budget: paper
  # budget/*.yaml only name the budget: Hydra reads `budget=cpu` as a group choice, which the line below
  # interpolates, only where the group has option files (a plain `budget` key never reaches the defaults
  # list), and it interpolates defaults from group choices alone, not from config values.
  - algo_budget: ${algo}_${budget}   # the budget's sizes for this algo (algo_budget/<algo>_<budget>.yaml)
  - recipe: null
  - override hydra/launcher: joblib  # `-m` runs the grid in parallel here; submitit_slurm or ray elsewhere

seed: 0          # seeds torch, the planner, the batch sampler and every env
progress: true   # tqdm bars on collection, training and evaluation
resume: null     # a run directory: continue that run from its last checkpoint (its own config is reused)
overwrite: false # true: a hydra.run.dir that holds an earlier run is cleared instead of refused

hydra:
  run:
    dir: runs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${hydra:runtime.choices.loss}_${hydra:runtime.choices.env}_s${seed}
  # A multirun's runs go in <sweep.dir>/<its overrides>, e.g. multirun/env=pendulum_m_l,recipe=mb_mino,seed=1:
  # the same command finds the same directories again, so a rerun skips finished runs and resumes killed
  # ones (docs/recipes.md, "Sweeps").
  sweep:
    dir: multirun
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [progress, logger, overwrite]  # how a run reports, not what it runs
  job_logging:  # Hydra's default, with plain lines on the console (train.log keeps the timestamps)
    formatters:
      plain:
        format: '%(message)s'
    handlers:
      console:
        formatter: plain
