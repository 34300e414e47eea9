"""The env stacks the recipes build: one domino env with its transforms, alone or as a vector of copies.

Every env is ``GymEnv`` → ``ConfounderSampler`` → ``DoubleToFloat`` → ``HistoryStack`` (the flow of
``docs/architecture.md``). Wherever several copies run at once (PPO's collection, model-based
collection, one copy per evaluated setting) they are one gymnasium ``SyncVectorEnv`` in this process,
wrapped once by TorchRL, with the transforms on the whole batch: one TorchRL step, one policy call
and one encoder call per step for all copies, where a ``SerialEnv`` paid TorchRL's per-env step
overhead for every copy and a ``ParallelEnv`` added inter-process copies on top (docs/performance.md,
"PPO's throughput").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import gymnasium as gym
from torchrl.envs import Compose, DoubleToFloat, GymEnv, GymWrapper, TransformedEnv

import domino_envs
from domino_envs import ConfounderSpace
from domino_envs.mujoco_confounded import MASS_AND_INERTIA, check_mass_scales
from torchrl_domino.transforms import ConfounderSampler, HistoryStack
from torchrl_domino.utils.checks import check_positive_ints


def _domino_transforms(
    history_len: int,
    split: str,
    settings: Mapping[str, float] | Sequence[Mapping[str, float]] | None,
    settings_shard: tuple[int, int] | None = None,
) -> Compose:
    return Compose(
        ConfounderSampler(split=split, settings=settings, settings_shard=settings_shard),
        DoubleToFloat(),
        HistoryStack(history_len=history_len),
    )


def make_env(
    env_id: str,
    episode_len: int,
    history_len: int,
    split: str = "train",
    settings: Mapping[str, float] | Sequence[Mapping[str, float]] | None = None,
    settings_shard: tuple[int, int] | None = None,
    gym_kwargs: Mapping[str, Any] | None = None,
) -> TransformedEnv:
    """One domino env: random settings of ``split`` per episode, or the fixed ``settings``
    (``settings_shard``: see :class:`~torchrl_domino.transforms.ConfounderSampler`). ``gym_kwargs`` go
    to ``gymnasium.make`` (``{"mass_scales": "body_mass"}`` for a MuJoCo env).

    Writes ``observation`` (float32), ``confounders``, ``setting_id``, ``history`` ``[H, 2·o+a]`` and
    ``history_mask`` ``[H]``.
    """
    domino_envs.check_env_id(env_id)
    return TransformedEnv(
        GymEnv(env_id, max_episode_steps=episode_len, **(gym_kwargs or {})),
        _domino_transforms(history_len, split, settings, settings_shard),
    )


def make_vector_env(
    env_id: str,
    episode_len: int,
    history_len: int,
    num_envs: int,
    split: str = "train",
    settings: Sequence[Mapping[str, float]] | None = None,
    gym_kwargs: Mapping[str, Any] | None = None,
) -> TransformedEnv:
    """``num_envs`` copies of :func:`make_env`'s env as one env of ``batch_size == [num_envs]``
    (``gym_kwargs``: as there).

    A gymnasium ``SyncVectorEnv`` steps the copies in this process, in ``AutoresetMode.DISABLED`` so
    that TorchRL resets exactly the copies that are done (``"_reset"``), and the transforms act on the
    whole batch. Copy ``i`` is what ``make_env`` would give with ``settings_shard=(i, num_envs)``,
    seeded with the vector's seed ``+ i``: it draws random settings of ``split``, or, with
    ``settings``, cycles through entries ``i, i + num_envs, …`` (one setting per copy when
    ``len(settings) == num_envs``), so one :func:`~torchrl_domino.transforms.schedule_settings` call
    spreads a schedule over the copies. A policy acts on all copies in one call.

    Why not ``GymEnv(env_id, num_envs=N)``: TorchRL builds an ``AsyncVectorEnv`` there, one process
    per copy, whose inter-process copies cost more than these envs' physics.
    """
    domino_envs.check_env_id(env_id)
    check_positive_ints(num_envs=num_envs)
    make_copy = partial(gym.make, env_id, max_episode_steps=episode_len, **(gym_kwargs or {}))
    vector = gym.vector.SyncVectorEnv(
        [make_copy] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )
    return TransformedEnv(GymWrapper(vector), _domino_transforms(history_len, split, settings))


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
        num_envs: copies that collect at once in the model-free recipe (one vector env); each
            rollout is ``rollout_len`` steps of every copy.
        gym_id: any gymnasium MuJoCo id (``"Walker2d-v5"``): the env is then
            ``domino_envs.make_confounded(gym_id, train, test)``, registered (``recipes/env/mujoco.yaml``).
        train / test: with ``gym_id``, confounder name (``mass``, ``damping``) -> value set (``None``,
            or a name left out: the paper's MuJoCo sets).
        mass_scales: what a MuJoCo env's ``mass`` scales, passed to every env the factory makes
            (collection, planning, evaluation): ``"mass_and_inertia"`` (the default: ``body_mass`` and
            ``body_inertia``) or ``"body_mass"`` (``body_mass`` only, as the official DOMINO code);
            see ``domino_envs/mujoco_confounded.py``. Pendulum and CartPole, not MuJoCo envs, refuse
            ``"body_mass"``.
    """

    env_id: str | None = None
    episode_len: int = 200
    history_len: int = 10
    num_envs: int = 2
    gym_id: str | None = None
    train: Mapping[str, Sequence[float]] | None = None
    test: Mapping[str, Sequence[float]] | None = None
    mass_scales: str = MASS_AND_INERTIA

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
            "env.", episode_len=self.episode_len, history_len=self.history_len, num_envs=self.num_envs
        )
        try:
            check_mass_scales(self.mass_scales)
        except ValueError as error:
            raise ValueError(f"env.{error}") from None
        if self.mass_scales != MASS_AND_INERTIA and not domino_envs.is_mujoco_env(self.env_id):
            raise ValueError(
                f"env.mass_scales={self.mass_scales!r} is for the MuJoCo envs (it picks whether mass scales "
                f"body_inertia too), and {self.env_id} is not one; leave it at {MASS_AND_INERTIA!r}"
            )

    def gym_kwargs(self) -> dict[str, Any]:
        """What ``gymnasium.make`` gets for every env of the factory: ``mass_scales`` where it is not the
        default (so Pendulum and CartPole, which take no such argument, get nothing)."""
        return {} if self.mass_scales == MASS_AND_INERTIA else {"mass_scales": self.mass_scales}

    def collection_env(self, split: str = "train") -> TransformedEnv:
        """The model-free recipe's ``num_envs`` copies, drawing random settings of ``split``."""
        return self.vector_env(self.num_envs, split)

    def planning_env(self, num_envs: int, split: str = "train") -> TransformedEnv:
        """``num_envs`` copies, one per trajectory (model-based) or task (PEARL): copy ``i`` takes
        entries ``i, i + num_envs, …`` of a :func:`~torchrl_domino.transforms.schedule_settings` list."""
        return self.vector_env(num_envs, split)

    def evaluation_env(self, settings: Sequence[Mapping[str, float]]) -> TransformedEnv:
        """One copy per setting in ``settings``, each fixed to it: ``batch_size == [len(settings)]``."""
        return self.vector_env(len(settings), settings=settings)

    def vector_env(
        self, num_envs: int, split: str = "train", settings: Sequence[Mapping[str, float]] | None = None
    ) -> TransformedEnv:
        return make_vector_env(
            self.env_id, self.episode_len, self.history_len, num_envs, split, settings, self.gym_kwargs()
        )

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


def check_evaluation_counts(eval_train_settings: int | None, eval_test_settings: int | None) -> None:
    """Refuses an ``algo.eval_train_settings`` / ``algo.eval_test_settings`` that is neither a positive
    int nor ``None`` (all settings), by name."""
    check_positive_ints(
        "algo.",
        or_none="or null (all settings)",
        eval_train_settings=eval_train_settings,
        eval_test_settings=eval_test_settings,
    )


def evaluation_settings(space: ConfounderSpace, split: str, max_settings: int | None) -> list[dict]:
    """The settings of ``split`` to evaluate: all of them, or ``max_settings`` spread evenly over the
    split's Cartesian product (deterministic, so every iteration and every run sees the same ones)."""
    check_positive_ints(or_none="or null (all settings)", max_settings=max_settings)
    settings = space.settings(split)
    return [settings[i] for i in spread_indices(len(settings), max_settings)]


def spread_indices(length: int, count: int | None) -> list[int]:
    """``count`` indices spread evenly over ``range(length)``, each in the middle of its share (all of
    them for ``None`` or a ``count`` of ``length`` or more)."""
    if count is None or count >= length:
        return list(range(length))
    step = length / count
    return [int(i * step + step / 2) for i in range(count)]
