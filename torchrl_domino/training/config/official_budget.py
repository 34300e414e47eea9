"""What the official code behind the paper's figures runs per env, where it differs by env.

``budget=official`` (``recipes/algo_budget/mb_official.yaml``) holds the values that are the same for
every env; this table holds the rest, read by the recipe through the resolvers
``${domino_official_episode_len:<env_id>}`` and ``${domino_official_mass_scales:<env_id>}``.
Source: the DOMINO release ``YaoMarkMu/DOMINO_MB-MetaRL``, ``domino/envs/config.py``
(``get_environment_config``), which overwrites the run script's ``max_path_length`` per env;
docs/recipes.md ("budget=official") sets every value beside the appendix's.
"""

from __future__ import annotations

from dataclasses import dataclass

import domino_envs


@dataclass(frozen=True)
class OfficialEnvBudget:
    """One env's row of ``domino/envs/config.py``.

    Attributes:
        episode_len: ``max_path_length``, for collection and test episodes.
        test_rollouts: ``test_num_rollouts``: test episodes per test range (a range is one value pair of
            each confounder's test set, e.g. mass and damping both in {0.4, 0.5}); for information: the
            recipe plays each test setting once (docs/recipes.md says why).
    """

    episode_len: int
    test_rollouts: int


OFFICIAL_ENVS: dict[str, OfficialEnvBudget] = {
    "domino_envs/HalfCheetah-m-d-v0": OfficialEnvBudget(episode_len=1000, test_rollouts=10),
    "domino_envs/Ant-m-d-v0": OfficialEnvBudget(episode_len=1000, test_rollouts=20),
    "domino_envs/CrippledAnt-m-d-v0": OfficialEnvBudget(episode_len=1000, test_rollouts=10),
    "domino_envs/CrippledHalfCheetah-m-d-v0": OfficialEnvBudget(episode_len=1000, test_rollouts=10),
    "domino_envs/SlimHumanoid-m-d-v0": OfficialEnvBudget(episode_len=1000, test_rollouts=10),
    "domino_envs/Hopper-m-d-v0": OfficialEnvBudget(episode_len=500, test_rollouts=10),
    "domino_envs/CartPoleSwingUp-f-l-v0": OfficialEnvBudget(episode_len=500, test_rollouts=10),
    "domino_envs/Pendulum-m-l-v0": OfficialEnvBudget(episode_len=500, test_rollouts=10),
}


def official_env_budget(env_id: str) -> OfficialEnvBudget:
    """``env_id``'s row; a one-line error for an env the official code does not run."""
    domino_envs.check_env_id(env_id)
    if env_id not in OFFICIAL_ENVS:
        raise ValueError(
            f"budget=official has no values for {env_id!r}: the official code runs {', '.join(OFFICIAL_ENVS)}"
        )
    return OFFICIAL_ENVS[env_id]


def official_episode_len(env_id: str) -> int:
    """The resolver ``${domino_official_episode_len:<env_id>}``: the official ``max_path_length``."""
    return official_env_budget(env_id).episode_len


def official_mass_scales(env_id: str) -> str:
    """The resolver ``${domino_official_mass_scales:<env_id>}``: ``"body_mass"`` on the MuJoCo envs,
    whose official classes scale ``model.body_mass`` only and leave the inertia
    (``domino/envs/half_cheetah_env.py`` and its siblings); ``"mass_and_inertia"`` (the option's
    default, and the only value Pendulum and CartPole take) elsewhere."""
    official_env_budget(env_id)
    return "body_mass" if domino_envs.is_mujoco_env(env_id) else "mass_and_inertia"
