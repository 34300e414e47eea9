# What every env option shares; each env/<name>.yaml adds its env_id (docs/recipes.md, `env`).
defaults:
  - _schema
  - _self_

_target_: torchrl_domino.training.DominoEnvFactory
episode_len: 200       # the model-based recipe collects 200-step trajectories (App. D.1)
history_len: ${encoder.history_len}
num_envs: 2            # copies that collect at once in the PPO recipe (one vector env in this process)
mass_scales: mass_and_inertia  # what a MuJoCo env's mass scales; body_mass: body_mass only (official code)
