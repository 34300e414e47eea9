"""Hopper-m-d, on gymnasium's Hopper-v5 model (frame skip 4).

The paper's Table 3 has no Hopper row; the sets are the official code's, which match the paper's
Hopper t-SNE caption: mass and damping train (0.5, 0.75, 1.0, 1.25, 1.5), test (0.25, 0.375, 1.75, 2.0).

Observation (11): ``qpos[1:]`` (5) then ``qvel`` clipped to ±10 (6); ``obs[5]`` is the forward velocity.
Reward: ``clip(v_x', ±10) + 1 − 1e-3·‖a‖²`` (the alive bonus is paid on every step). No termination.
"""

from __future__ import annotations

from gymnasium.envs.mujoco.hopper_v5 import HopperEnv

from domino_envs.confounders import ConfounderSpace, scale
from domino_envs.mujoco_confounded import LocomotionReward, MujocoConfounded

HOPPER_TRAIN = (0.5, 0.75, 1.0, 1.25, 1.5)
HOPPER_TEST = (0.25, 0.375, 1.75, 2.0)


class HopperMassDamping(MujocoConfounded, HopperEnv):
    """``domino_envs/Hopper-m-d-v0``: mass and damping scales."""

    confounder_space = ConfounderSpace(
        (
            scale("mass", HOPPER_TRAIN, HOPPER_TEST, "scale of every body's mass and inertia"),
            scale("damping", HOPPER_TRAIN, HOPPER_TEST, "scale of every joint's damping"),
        )
    )
    reward_terms = LocomotionReward(forward_weight=1.0, ctrl_weight=1e-3, alive_bonus=1.0, velocity_clip=10.0)
    excluded_positions = 1
    gym_kwargs = {"terminate_when_unhealthy": False}
