"""domino_envs: the eight multi-confounded environments of DOMINO (NeurIPS 2022, Appendix C).

Importing the package registers the gymnasium ids below. It depends on gymnasium, mujoco and numpy
only (never torch), so any RL library can use it::

    import gymnasium as gym
    import domino_envs

    env = gym.make("domino_envs/HalfCheetah-m-d-v0")
    space = env.unwrapped.confounder_space        # names, train and test value sets
    env.unwrapped.set_confounders({"mass": 1.5, "damping": 0.4})
    obs, info = env.reset(seed=0)                  # the setting takes effect at this reset
    r = env.unwrapped.reward_fn(obs_batch, action_batch, next_obs_batch)  # numpy or torch

The MuJoCo envs take ``mass_scales="body_mass"`` (``mass`` then scales ``body_mass`` only, as the official
DOMINO code does; the default ``"mass_and_inertia"`` scales the inertia too: ``mujoco_confounded.py``)::

    env = gym.make("domino_envs/HalfCheetah-m-d-v0", mass_scales="body_mass")

Any other gymnasium MuJoCo env gets the same confounders (``any_mujoco.py``)::

    env = domino_envs.make_confounded("Walker2d-v5", train={"mass": (0.75, 1.0, 1.25)})
    env_id = domino_envs.register_confounded(None, "Walker2d-v5")  # "domino_envs/Walker2d-m-d-v5"

Such an env has no ``reward_fn`` unless one is passed: its reward is gymnasium's, which the
observation generally cannot reproduce.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from domino_envs.confounders import SPLITS, Confounder, ConfounderSpace, Setting

if TYPE_CHECKING:
    from domino_envs.any_mujoco import make_confounded, register_confounded

__all__ = [
    "ENV_IDS",
    "ENV_SPECS",
    "SPLITS",
    "Confounder",
    "ConfounderSpace",
    "EnvSpec",
    "Setting",
    "check_env_id",
    "is_mujoco_env",
    "make_confounded",
    "register_confounded",
]


@dataclass(frozen=True)
class EnvSpec:
    """What registration needs: the id, the class, and the episode length."""

    env_id: str
    entry_point: str
    max_episode_steps: int


# Episode lengths follow the official DOMINO code, except Pendulum, which the paper says runs 200
# steps. The model-based recipe collects shorter (200-step) trajectories through max_episode_steps.
ENV_SPECS: tuple[EnvSpec, ...] = (
    EnvSpec(
        "domino_envs/CartPoleSwingUp-f-l-v0",
        "domino_envs.cartpole_swingup:CartPoleSwingUpForceLength",
        500,
    ),
    EnvSpec("domino_envs/Pendulum-m-l-v0", "domino_envs.pendulum:PendulumMassLength", 200),
    EnvSpec("domino_envs/HalfCheetah-m-d-v0", "domino_envs.half_cheetah:HalfCheetahMassDamping", 1000),
    EnvSpec("domino_envs/Ant-m-d-v0", "domino_envs.ant:AntMassDamping", 1000),
    EnvSpec("domino_envs/SlimHumanoid-m-d-v0", "domino_envs.slim_humanoid:SlimHumanoidMassDamping", 1000),
    EnvSpec("domino_envs/Hopper-m-d-v0", "domino_envs.hopper:HopperMassDamping", 500),
    EnvSpec("domino_envs/CrippledAnt-m-d-v0", "domino_envs.ant:CrippledAnt", 1000),
    EnvSpec("domino_envs/CrippledHalfCheetah-m-d-v0", "domino_envs.half_cheetah:CrippledHalfCheetah", 1000),
)
ENV_IDS: tuple[str, ...] = tuple(spec.env_id for spec in ENV_SPECS)


def check_env_id(env_id: str) -> str:
    """Returns ``env_id`` if it is a domino env (one of the eight, or one that ``register_confounded``
    registered in this process), else raises ``ValueError`` listing the valid ids."""
    if env_id in ENV_IDS:
        return env_id
    from domino_envs.any_mujoco import is_registered_confounded

    if not is_registered_confounded(env_id):
        raise ValueError(
            f"unknown env id {env_id!r}; choose one of {', '.join(ENV_IDS)}, or an id registered with "
            "domino_envs.register_confounded"
        )
    return env_id


def is_mujoco_env(env_id: str) -> bool:
    """Whether the domino env ``env_id`` (as :func:`check_env_id` accepts it) is a MuJoCo env: one whose
    ``mass`` scales ``body_mass`` and which takes ``mass_scales`` (``mujoco_confounded.py``). Pendulum
    and CartPole are not. Imports mujoco."""
    from gymnasium.envs.registration import load_env_creator

    from domino_envs.any_mujoco import is_registered_confounded
    from domino_envs.mujoco_confounded import MujocoScaling

    if is_registered_confounded(check_env_id(env_id)):
        return True
    creator = load_env_creator(gym.spec(env_id).entry_point)
    return isinstance(creator, type) and issubclass(creator, MujocoScaling)


# make_confounded and register_confounded load on first use: they import mujoco, which the eight ids and
# check_env_id on them do not need.
_LAZY = ("make_confounded", "register_confounded")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from domino_envs import any_mujoco

        return getattr(any_mujoco, name)
    raise AttributeError(f"module 'domino_envs' has no attribute {name!r}")


def _register_all() -> None:
    for spec in ENV_SPECS:
        if spec.env_id not in gym.registry:
            gym.register(
                id=spec.env_id,
                entry_point=spec.entry_point,
                max_episode_steps=spec.max_episode_steps,
            )


_register_all()
