# @package _global_
# budget=paper with the official envs' mass rule, nothing else: the mass confounder scales body_mass and
# leaves the inertia (domino/envs/half_cheetah_env.py: `self.model.body_mass[:] = mass`), on the MuJoCo
# envs; Pendulum and CartPole keep their own rule (env.mass_scales, docs/envs.md).
defaults:
  - mb_paper
  - _self_

env:
  mass_scales: ${domino_official_mass_scales:${env.env_id}}
