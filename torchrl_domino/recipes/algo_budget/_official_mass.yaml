# @package _global_
# The official envs' mass rule: the mass confounder scales body_mass and leaves the inertia
# (domino/envs/half_cheetah_env.py: `self.model.body_mass[:] = mass`), on the MuJoCo envs; Pendulum and
# CartPole keep their own rule (env.mass_scales, docs/envs.md). An ingredient of the ablation cells.
env:
  mass_scales: ${domino_official_mass_scales:${env.env_id}}
