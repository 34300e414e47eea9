"""Ant-m-d and CrippledAnt-m-d (paper Table 3), on gymnasium's Ant-v5 model.

Observation (27): ``qpos[2:]`` (13: torso height, orientation quaternion, 8 joint angles) then ``qvel``
(14); ``obs[0]`` is the torso height and ``obs[13]`` the forward velocity. The contact forces are left
out of the observation, so the reward has no contact cost.
Reward: ``v_x' + 1·[0.2 ≤ z' ≤ 1.0] − 0.5·‖a‖²``. Terminates when the torso leaves that height range.
"""

from __future__ import annotations

from gymnasium.envs.mujoco.ant_v5 import AntEnv

from domino_envs.confounders import MUJOCO_TEST, MUJOCO_TRAIN, Confounder, ConfounderSpace, scale
from domino_envs.mujoco_confounded import NO_CRIPPLE, LocomotionReward, MujocoConfounded

MASS = scale("mass", MUJOCO_TRAIN, MUJOCO_TEST, "scale of every body's mass and inertia")
DAMPING = scale("damping", MUJOCO_TRAIN, MUJOCO_TEST, "scale of every joint's damping")


class AntMassDamping(MujocoConfounded, AntEnv):
    """``domino_envs/Ant-m-d-v0``: mass and damping scales."""

    confounder_space = ConfounderSpace((MASS, DAMPING))
    reward_terms = LocomotionReward(
        forward_weight=1.0,
        ctrl_weight=0.5,
        alive_bonus=1.0,
        healthy_z=(0.2, 1.0),
        terminate_when_unhealthy=True,
    )
    excluded_positions = 2
    gym_kwargs = {"include_cfrc_ext_in_observation": False}


class CrippledAnt(AntMassDamping):
    """``domino_envs/CrippledAnt-m-d-v0``: mass, damping and one crippled leg.

    A crippled leg's two actuators are zeroed: leg 0 -> actuators (2, 3), 1 -> (4, 5), 2 -> (6, 7),
    3 -> (0, 1), as in CaDM. Training cripples legs 0-2 and testing leg 3. ``-1`` means no cripple.
    """

    confounder_space = ConfounderSpace(
        (
            MASS,
            DAMPING,
            Confounder(
                name="crippled_leg",
                train=(0, 1, 2),
                test=(3,),
                nominal=NO_CRIPPLE,
                choices=(NO_CRIPPLE, 0, 1, 2, 3),
                doc="index of the crippled leg, -1 for none",
            ),
        )
    )
    cripple_name = "crippled_leg"
    crippled_actuators = {0: (2, 3), 1: (4, 5), 2: (6, 7), 3: (0, 1)}
