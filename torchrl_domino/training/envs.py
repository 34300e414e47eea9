"""The env stacks the recipes build: one domino env with its transforms, batched for collection and
evaluation.

Every env is ``GymEnv`` → ``ConfounderSampler`` → ``DoubleToFloat`` → ``HistoryStack`` (the flow of
``docs/architecture.md``). The model-free recipe collects with copies in a ``ParallelEnv`` so both
cores step physics. Where the CEM planner acts, it is the cost, not the physics: model-based collection
runs one copy per trajectory of an iteration in a ``SerialEnv``, and evaluation one copy per evaluated
setting, so that each planner call plans every env at once (a batch of B envs costs far less than B
calls, ``docs/performance.md``; a process per env would cost more memory than it saves time).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial

import gymnasium as gym
from torchrl.envs import Compose, DoubleToFloat, EnvBase, GymEnv, ParallelEnv, SerialEnv, TransformedEnv

import domino_envs
from domino_envs import ConfounderSpace
from torchrl_domino._checks import check_positive_ints
from torchrl_domino.transforms import ConfounderSampler, HistoryStack


def make_env(
    env_id: str,
    episode_len: int,
    history_len: int,
    split: str = "train",
    settings: Mapping[str, float] | Sequence[Mapping[str, float]] | None = None,
    settings_shard: tuple[int, int] | None = None,
) -> TransformedEnv:
    """One domino env: random settings of ``split`` per episode, or the fixed ``settings``
    (``settings_shard``: see :class:`~torchrl_domino.transforms.ConfounderSampler`).

    Writes ``observation`` (float32), ``confounders``, ``setting_id``, ``history`` ``[H, 2·o+a]`` and
    ``history_mask`` ``[H]``.
    """
    domino_envs.check_env_id(env_id)
    return TransformedEnv(
        GymEnv(env_id, max_episode_steps=episode_len),
        Compose(
            ConfounderSampler(split=split, settings=settings, settings_shard=settings_shard),
            DoubleToFloat(),
            HistoryStack(history_len=history_len),
        ),
    )


def _make_worker_env(
    env_id: str, episode_len: int, history_len: int, split: str, settings_shard: tuple[int, int]
) -> TransformedEnv:
    return make_env(env_id, episode_len, history_len, split, settings_shard=settings_shard)


def make_collection_env(
    env_id: str, episode_len: int, history_len: int, num_workers: int, split: str = "train"
) -> EnvBase:
    """``num_workers`` copies in a ``ParallelEnv`` (a plain env when ``num_workers == 1``).

    They draw random settings of ``split``; worker ``i`` holds ``settings_shard=(i, num_workers)``, so
    :func:`~torchrl_domino.transforms.schedule_settings` gives each worker its own part of a schedule.
    """
    if num_workers == 1:
        return make_env(env_id, episode_len, history_len, split)
    return ParallelEnv(
        num_workers,
        partial(_make_worker_env, env_id, episode_len, history_len, split),
        create_env_kwargs=[{"settings_shard": (i, num_workers)} for i in range(num_workers)],
        mp_start_method="fork",
    )


def make_planning_env(
    env_id: str, episode_len: int, history_len: int, num_envs: int, split: str = "train"
) -> SerialEnv:
    """``num_envs`` copies in one ``SerialEnv`` (``batch_size == [num_envs]``), drawing random settings
    of ``split``; copy ``i`` holds ``settings_shard=(i, num_envs)``, so one
    :func:`~torchrl_domino.transforms.schedule_settings` call gives copy ``i`` entries ``i, i + num_envs,
    …`` of the schedule. A planner policy plans all of them in one call."""
    check_positive_ints(num_envs=num_envs)
    return SerialEnv(
        num_envs,
        [
            partial(_make_worker_env, env_id, episode_len, history_len, split, (i, num_envs))
            for i in range(num_envs)
        ],
    )


def make_evaluation_env(
    env_id: str, episode_len: int, history_len: int, settings: Sequence[Mapping[str, float]]
) -> SerialEnv:
    """One env per setting in ``settings``, each fixed to its setting: ``batch_size == [len(settings)]``."""
    return SerialEnv(
        len(settings),
        [partial(make_env, env_id, episode_len, history_len, settings=dict(s)) for s in settings],
    )


def confounded_env_id(
    gym_id: str,
    train: Mapping[str, Sequence[float]] | None = None,
    test: Mapping[str, Sequence[float]] | None = None,
) -> str:
    """Registers ``domino_envs.make_confounded(gym_id, train, test)`` under its default id and returns
    the id (``Walker2d-v5`` -> ``domino_envs/Walker2d-m-d-v5``). ``recipes/env/mujoco.yaml`` computes
    ``env.env_id`` with it (the resolver ``${domino_confounded_env_id:...}``), so every value that reads
    ``${env.env_id}`` finds the env registered, in whichever process resolves the config."""
    return domino_envs.register_confounded(None, gym_id, train, test)


def require_reward_fn(info: EnvInfo) -> None:
    """Raises ``ValueError`` unless the env has the exact ``reward_fn`` that a model-based planner needs."""
    if info.reward_fn is None:
        raise ValueError(
            f"{info.env_id} has no reward_fn, and the model-based recipe's planner needs the env's exact "
            "reward as a function of (obs, action, next_obs); train it with a PPO recipe "
            "(recipe=ppo_domino), or register it with domino_envs.register_confounded(..., reward_fn=...)"
        )


def registered_episode_len(env_id: str) -> int:
    """The episode length ``env_id`` is registered with: 200 for Pendulum, 500 for CartPole and Hopper,
    1000 for the other MuJoCo envs. The model-free recipe evaluates and pre-trains on full episodes, as
    Table 1 reports them, through the resolver ``${domino_registered_episode_len:<env_id>}``."""
    domino_envs.check_env_id(env_id)
    return gym.spec(env_id).max_episode_steps


@dataclass(frozen=True)
class DominoEnvFactory:
    """The env of a recipe: which domino env, how long its episodes are, how many copies collect.

    Args:
        env_id: one of ``domino_envs.ENV_IDS``, or an id registered with
            ``domino_envs.register_confounded``; with ``gym_id``, the id to register it under (``None``:
            ``domino_envs/<Name>-m-d-v<N>``).
        episode_len: steps per episode (the model-based recipe collects 200-step trajectories).
        history_len: H_past of ``HistoryStack`` (the encoder's).
        num_workers: ``ParallelEnv`` workers for the model-free recipe's collection (one per core).
        gym_id: any gymnasium MuJoCo id (``"Walker2d-v5"``): the env is then
            ``domino_envs.make_confounded(gym_id, train, test)``, registered (``recipes/env/mujoco.yaml``).
        train / test: with ``gym_id``, confounder name (``mass``, ``damping``) -> value set (``None``,
            or a name left out: the paper's MuJoCo sets).
    """

    env_id: str | None = None
    episode_len: int = 200
    history_len: int = 10
    num_workers: int = 2
    gym_id: str | None = None
    train: Mapping[str, Sequence[float]] | None = None
    test: Mapping[str, Sequence[float]] | None = None

    def __post_init__(self) -> None:
        if self.gym_id is not None:
            env_id = domino_envs.register_confounded(self.env_id, self.gym_id, self.train, self.test)
            sets = gym.spec(env_id).kwargs  # the checked sets, as plain tuples
            object.__setattr__(self, "env_id", env_id)
            object.__setattr__(self, "train", sets["train"])
            object.__setattr__(self, "test", sets["test"])
        elif self.env_id is None:
            raise ValueError("env.env_id=None: give a domino env id, or a gymnasium MuJoCo id as env.gym_id")
        elif self.train is not None or self.test is not None:
            raise ValueError(
                f"env.train / env.test are for env.gym_id (a confounded gymnasium MuJoCo env); "
                f"{self.env_id} has its own sets"
            )
        domino_envs.check_env_id(self.env_id)
        check_positive_ints(
            "env.", episode_len=self.episode_len, history_len=self.history_len, num_workers=self.num_workers
        )

    def collection_env(self, split: str = "train") -> EnvBase:
        return make_collection_env(self.env_id, self.episode_len, self.history_len, self.num_workers, split)

    def planning_env(self, num_envs: int, split: str = "train") -> SerialEnv:
        return make_planning_env(self.env_id, self.episode_len, self.history_len, num_envs, split)

    def evaluation_env(self, settings: Sequence[Mapping[str, float]]) -> SerialEnv:
        return make_evaluation_env(self.env_id, self.episode_len, self.history_len, settings)

    def info(self) -> EnvInfo:
        return env_info(self.env_id)


@dataclass(frozen=True)
class EnvInfo:
    """What the models and the planner need to know about an env, read without building a TorchRL env."""

    env_id: str
    obs_dim: int
    act_dim: int
    action_low: list[float]
    action_high: list[float]
    confounder_space: ConfounderSpace
    reward_fn: object | None  # None: no exact reward (a generic MuJoCo env), so no planner
    done_fn: object | None  # None: the planner assumes no termination


def env_info(env_id: str) -> EnvInfo:
    """Shapes, bounds, confounders and the batched reward/termination functions of ``env_id``
    (``None`` where the env has none: ``domino_envs.make_confounded`` without ``reward_fn=``)."""
    domino_envs.check_env_id(env_id)
    gym_env = gym.make(env_id)
    unwrapped = gym_env.unwrapped
    info = EnvInfo(
        env_id=env_id,
        obs_dim=int(gym_env.observation_space.shape[0]),
        act_dim=int(gym_env.action_space.shape[0]),
        action_low=[float(x) for x in gym_env.action_space.low],
        action_high=[float(x) for x in gym_env.action_space.high],
        confounder_space=unwrapped.confounder_space,
        reward_fn=getattr(unwrapped, "reward_fn", None),
        done_fn=getattr(unwrapped, "done_fn", None),
    )
    gym_env.close()
    return info


def evaluation_settings(space: ConfounderSpace, split: str, max_settings: int | None) -> list[dict]:
    """The settings of ``split`` to evaluate: all of them, or ``max_settings`` spread evenly over the
    split's Cartesian product (deterministic, so every iteration and every run sees the same ones)."""
    check_positive_ints(or_none="or null (all settings)", max_settings=max_settings)
    settings = space.settings(split)
    if max_settings is None or max_settings >= len(settings):
        return settings
    step = len(settings) / max_settings
    return [settings[int(i * step + step / 2)] for i in range(max_settings)]
