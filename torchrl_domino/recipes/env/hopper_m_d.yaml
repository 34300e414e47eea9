# Hopper-m-d-v0: see docs/envs.md for its confounders and train/test sets.
_target_: torchrl_domino.training.DominoEnvFactory
env_id: domino_envs/Hopper-m-d-v0
episode_len: 200       # the model-based recipe collects 200-step trajectories (App. D.1)
history_len: ${encoder.history_len}
num_workers: 2         # ParallelEnv workers that collect in the PPO recipe (one per core)
