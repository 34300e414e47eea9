"""HalfCheetah-m-d and CrippledHalfCheetah-m-d (paper Table 3), on gymnasium's HalfCheetah-v5 model.

Observation (17): ``qpos[1:]`` (8) then ``qvel`` (9); ``obs[8]`` is the forward velocity.
Reward: ``v_x' − 0.1·‖a‖²`` with ``v_x'`` the root velocity after the step. No termination.
"""

from __future__ import annotations

from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv

from domino_envs.confounders import MUJOCO_TEST, MUJOCO_TRAIN, Confounder, ConfounderSpace, scale
from domino_envs.mujoco_confounded import NO_CRIPPLE, LocomotionReward, MujocoConfounded

MASS = scale("mass", MUJOCO_TRAIN, MUJOCO_TEST, "scale of every body's mass and inertia")
DAMPING = scale("damping", MUJOCO_TRAIN, MUJOCO_TEST, "scale of every joint's damping")


class HalfCheetahMassDamping(MujocoConfounded, HalfCheetahEnv):
    """``domino_envs/HalfCheetah-m-d-v0``: mass and damping scales."""

    confounder_space = ConfounderSpace((MASS, DAMPING))
    reward_terms = LocomotionReward(forward_weight=1.0, ctrl_weight=0.1)
    excluded_positions = 1


class CrippledHalfCheetah(HalfCheetahMassDamping):
    """``domino_envs/CrippledHalfCheetah-m-d-v0``: mass, damping and one crippled actuator.

    The paper's table writes the crippled leg as {0} (train) and {1} (test): CaDM's train/test flags.
    As in CaDM's code, training cripples one of actuators 0-3 (back thigh, back shin, back foot, front
    thigh) and testing one of actuators 4-5 (front shin, front foot). ``-1`` means no cripple.
    """

    confounder_space = ConfounderSpace(
        (
            MASS,
            DAMPING,
            Confounder(
                name="crippled_joint",
                train=(0, 1, 2, 3),
                test=(4, 5),
                nominal=NO_CRIPPLE,
                choices=(NO_CRIPPLE, 0, 1, 2, 3, 4, 5),
                doc="index of the zeroed actuator, -1 for none",
            ),
        )
    )
    cripple_name = "crippled_joint"
    crippled_actuators = {joint: (joint,) for joint in range(6)}
