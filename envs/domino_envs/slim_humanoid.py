"""SlimHumanoid-m-d (paper Table 3), the MBBL benchmark's humanoid on gymnasium's Humanoid-v5 model.

Observation (45): ``qpos[2:]`` (22) then ``qvel`` (23); the cinert, cvel, actuator-force and
contact-force parts of Humanoid-v5 are dropped. ``obs[0]`` is the torso height, ``obs[22]`` the forward
velocity.
Reward (MBBL): ``(0.25 / 0.015)·v_x' − 0.1·‖a‖² + 5·[1.0 ≤ z' ≤ 2.0]``, where 0.015 s is the control
step (timestep 0.003 × frame skip 5). The episode never terminates.
"""

from __future__ import annotations

from gymnasium.envs.mujoco.humanoid_v5 import HumanoidEnv

from domino_envs.confounders import ConfounderSpace, scale
from domino_envs.mujoco_confounded import LocomotionReward, MujocoConfounded

SLIM_TRAIN = (0.80, 0.90, 1.0, 1.15, 1.25)
SLIM_TEST = (0.60, 0.70, 1.50, 1.60)


class SlimHumanoidMassDamping(MujocoConfounded, HumanoidEnv):
    """``domino_envs/SlimHumanoid-m-d-v0``: mass and damping scales."""

    confounder_space = ConfounderSpace(
        (
            scale("mass", SLIM_TRAIN, SLIM_TEST, "scale of every body's mass and inertia"),
            scale("damping", SLIM_TRAIN, SLIM_TEST, "scale of every joint's damping"),
        )
    )
    reward_terms = LocomotionReward(
        forward_weight=0.25 / 0.015, ctrl_weight=0.1, alive_bonus=5.0, healthy_z=(1.0, 2.0)
    )
    excluded_positions = 2
    gym_kwargs = {
        "include_cinert_in_observation": False,
        "include_cvel_in_observation": False,
        "include_qfrc_actuator_in_observation": False,
        "include_cfrc_ext_in_observation": False,
        "terminate_when_unhealthy": False,
    }
