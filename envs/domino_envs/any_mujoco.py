"""Any gymnasium MuJoCo env, confounded by mass and damping: ``make_confounded`` and ``register_confounded``.

``make_confounded("Walker2d-v5")`` returns gymnasium's Walker2d with the confounder API of the eight envs
on its ``unwrapped`` (``confounder_space``, ``confounders``, ``set_confounders``, ``reset(options=
{"confounders": ...})``) and their physics: ``mass`` scales every body's mass and inertia (its mass
only with ``mass_scales="body_mass"``), ``damping`` every dof's damping, from the nominal arrays, then
``mj_setConst`` (``MujocoScaling`` in ``mujoco_confounded.py``: one implementation for all of them).
Observation, action, reward and termination are gymnasium's own, unchanged.

**No ``reward_fn`` unless you pass one.** A model-based planner needs the reward as an exact function of
``(obs, action, next_obs)``. The eight envs define theirs so that it holds; a generic env's reward
generally cannot be computed from its observations (the locomotion envs reward the change of an
x-position their observation drops, InvertedDoublePendulum penalises the tip's position, ...). So a
generic env has no ``reward_fn`` attribute, and the model-based recipe refuses it; PPO needs none.
Pass ``reward_fn=`` (and ``done_fn=``, if the env terminates) when you have an exact one.

The value sets and their checks are in ``any_mujoco_space.py``, the lookup of a gymnasium id's
``MujocoEnv`` class in ``gymnasium_mujoco.py``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.envs.registration import EnvSpec, parse_env_id

from domino_envs.any_mujoco_space import CONFOUNDER_NAMES, confounder_space
from domino_envs.confounders import Confounder, ConfounderSpace
from domino_envs.gymnasium_mujoco import mujoco_env_class
from domino_envs.mujoco_confounded import MujocoScaling, check_mass_scales

RewardFn = Callable[[Any, Any, Any], Any]
DoneFn = Callable[[Any], Any]

NAMESPACE = "domino_envs"
ENTRY_POINT = "domino_envs.any_mujoco:_create"  # what marks a registered generic env in gym.registry


class AnyMujocoConfounded(MujocoScaling):
    """Mixin put before a gymnasium ``MujocoEnv`` subclass by :func:`confounded_class`.

    It adds the physics of the confounders (:class:`~domino_envs.mujoco_confounded.MujocoScaling`) and
    keeps the gymnasium env's ``step``, adding ``info["confounders"]`` as the eight envs do. It sets
    ``reward_fn`` / ``done_fn`` only when given, so ``hasattr(env.unwrapped, "reward_fn")`` says whether
    a planner can score transitions with the env's exact reward.
    """

    def __init__(
        self, *, reward_fn: RewardFn | None = None, done_fn: DoneFn | None = None, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        if reward_fn is not None:
            self.reward_fn = reward_fn
        if done_fn is not None:
            self.done_fn = done_fn

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = super().step(action)  # type: ignore[misc]
        info["confounders"] = self.confounders
        return observation, reward, terminated, truncated, info


# Why a dynamically created subclass, and not a wrapper: the confounder API must be on ``env.unwrapped``,
# where ``ConfounderSampler`` and users of the eight envs look for it, and the setting must be applied
# inside ``reset`` after gymnasium has built the model but before its state reset (``mj_setConst``
# overwrites ``qpos``). A subclass with the mixin first in the bases gets both from the same ``Confounded``
# / ``MujocoScaling`` code as the eight: ``MujocoScaling.__init__`` stores the nominal arrays after the
# gymnasium ``__init__`` built the model, and ``Confounded.reset`` applies a pending setting before
# calling the gymnasium ``reset``. The class is cached per (gymnasium class, confounders), so every env
# of one id shares one class and ``confounder_space`` stays a class attribute, as on the eight.
@functools.cache
def confounded_class(base: type[MujocoEnv], confounders: tuple[Confounder, ...]) -> type[MujocoEnv]:
    """``class Confounded<Base>(AnyMujocoConfounded, base)`` with ``ConfounderSpace(confounders)``."""
    return type(
        f"Confounded{base.__name__}",
        (AnyMujocoConfounded, base),
        {
            "confounder_space": ConfounderSpace(confounders),
            "__module__": __name__,
            "__doc__": f"gymnasium's ``{base.__name__}``, confounded by {', '.join(CONFOUNDER_NAMES)}.",
        },
    )


def _check_callable(name: str, value: object, signature: str) -> None:
    if value is not None and not callable(value):
        raise ValueError(f"{name}={value!r} is not callable; give a function {signature}, or None")


def default_id(env_id: str) -> str:
    """The default id of a confounded gymnasium env: ``Walker2d-v5`` -> ``domino_envs/Walker2d-m-d-v5``."""
    namespace, name, version = parse_env_id(env_id)
    prefix = f"{namespace}-" if namespace else ""
    return f"{NAMESPACE}/{prefix}{name}-m-d" + (f"-v{version}" if version is not None else "")


def _check_name(name: object) -> str:
    hint = "give 'domino_envs/<Name>-v<N>', e.g. 'domino_envs/Walker2dHeavy-v0'"
    if not isinstance(name, str) or not name.startswith(f"{NAMESPACE}/"):
        raise ValueError(f"name={name!r} is not a domino_envs id; {hint}")
    try:
        parse_env_id(name)
    except gym.error.Error:
        raise ValueError(f"name={name!r} is not a well-formed gymnasium id; {hint}") from None
    return name


def confounded_spec(
    name: str | None,
    env_id: str,
    train: Mapping[str, object] | None = None,
    test: Mapping[str, object] | None = None,
    *,
    reward_fn: RewardFn | None = None,
    done_fn: DoneFn | None = None,
    max_episode_steps: int | None = None,
    **kwargs: Any,
) -> EnvSpec:
    """The gymnasium ``EnvSpec`` of ``env_id`` confounded (see :func:`register_confounded`); all input is
    checked here, before any env is built."""
    base_spec, _ = mujoco_env_class(env_id)
    spec_id = default_id(base_spec.id) if name is None else _check_name(name)
    space = confounder_space(train, test)
    _check_callable("reward_fn", reward_fn, "(obs, action, next_obs) -> reward, batched over [...]")
    _check_callable("done_fn", done_fn, "(next_obs) -> terminated, batched over [...]")
    if max_episode_steps is not None and (
        isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1
    ):
        raise ValueError(f"max_episode_steps={max_episode_steps!r} must be a positive int or None")
    if "mass_scales" in kwargs:
        check_mass_scales(kwargs["mass_scales"])
    env_kwargs: dict[str, Any] = {
        **base_spec.kwargs,
        **kwargs,
        "base_id": base_spec.id,
        "train": dict(space.train),
        "test": dict(space.test),
    }
    if reward_fn is not None:
        env_kwargs["reward_fn"] = reward_fn
    if done_fn is not None:
        env_kwargs["done_fn"] = done_fn
    return EnvSpec(
        id=spec_id,
        entry_point=ENTRY_POINT,
        nondeterministic=base_spec.nondeterministic,
        max_episode_steps=max_episode_steps or base_spec.max_episode_steps,
        kwargs=env_kwargs,
    )


def _create(
    *,
    base_id: str,
    train: Mapping[str, object] | None = None,
    test: Mapping[str, object] | None = None,
    **kwargs: Any,
) -> MujocoEnv:
    """The entry point of every confounded spec: the unwrapped env (``gym.make`` adds the wrappers)."""
    _, base = mujoco_env_class(base_id)
    return confounded_class(base, confounder_space(train, test).confounders)(**kwargs)


def make_confounded(
    env_id: str,
    train: Mapping[str, object] | None = None,
    test: Mapping[str, object] | None = None,
    *,
    reward_fn: RewardFn | None = None,
    done_fn: DoneFn | None = None,
    **make_kwargs: Any,
) -> gym.Env:
    """Any gymnasium MuJoCo env (e.g. ``"Walker2d-v5"``), confounded by ``mass`` and ``damping``.

    ``env.unwrapped`` has the eight envs' ``confounder_space``, ``confounders`` and
    ``set_confounders``; a setting takes effect at the next reset (or ``reset(options={"confounders":
    {...}})``), always scaled from the nominal model. The observation ``[obs_dim]``, the action
    ``[act_dim]``, the reward and the termination are the gymnasium env's own.

    Args:
        env_id: a registered gymnasium env built on ``MujocoEnv`` (any MuJoCo v5 id; v4 works too).
        train / test: confounder name (``mass``, ``damping``) -> value set; see :func:`confounder_space`
            (default: the paper's MuJoCo sets).
        reward_fn: the env's exact reward, batched: ``(obs [..., o], action [..., a], next_obs [..., o])
            -> [...]``, for a model-based planner. ``None`` (the default): the env has no ``reward_fn``,
            because a generic env's reward is generally not a function of its observations.
        done_fn: its exact termination, batched: ``next_obs [..., o] -> [...]`` bool (``None``: none).
        **make_kwargs: passed to ``gymnasium.make`` (``max_episode_steps``, ``render_mode``,
            ``mass_scales``: ``"mass_and_inertia"`` (the default) or ``"body_mass"``, see
            ``mujoco_confounded.py``, and the gymnasium env's own arguments, e.g.
            ``terminate_when_unhealthy=False``).

    Returns:
        The env, wrapped as ``gymnasium.make`` wraps it (``TimeLimit`` at the gymnasium env's episode
        length unless ``max_episode_steps`` is given).

    Raises:
        ValueError: before any env is built, for an id that is not a MuJoCo env, an unknown confounder
            name, an empty or invalid value set, a ``reward_fn`` / ``done_fn`` that is not callable, or a
            ``mass_scales`` other than the two above.
    """
    spec = confounded_spec(None, env_id, train, test, reward_fn=reward_fn, done_fn=done_fn)
    return gym.make(spec, **make_kwargs)


def register_confounded(
    name: str | None,
    env_id: str,
    train: Mapping[str, object] | None = None,
    test: Mapping[str, object] | None = None,
    *,
    reward_fn: RewardFn | None = None,
    done_fn: DoneFn | None = None,
    max_episode_steps: int | None = None,
    **kwargs: Any,
) -> str:
    """Registers :func:`make_confounded`'s env under a ``domino_envs/...`` id and returns the id.

    ``gymnasium.make(id)``, ``domino_envs.check_env_id`` and the recipes' ``DominoEnvFactory`` then
    accept it. Registration lasts for the process, as gymnasium's does: register again in a new process
    (forked workers inherit it).

    Args:
        name: the id, ``"domino_envs/<Name>[-v<N>]"``; ``None`` gives ``domino_envs/<Name>-m-d-v<N>``
            for ``env_id = "<Name>-v<N>"`` (``Walker2d-v5`` -> ``domino_envs/Walker2d-m-d-v5``).
        env_id, train, test, reward_fn, done_fn: as for :func:`make_confounded`.
        max_episode_steps: the episode length (default: the gymnasium env's).
        **kwargs: arguments of the gymnasium env (and ``mass_scales``), stored in the spec.

    Registering an id again with the same arguments does nothing; with other arguments it replaces the
    earlier registration (as ``gymnasium.register`` does). An id that gymnasium already holds for
    another env (one of the eight, say) is refused.

    Raises:
        ValueError: for the bad input of :func:`make_confounded`, a name outside ``domino_envs/``, or a
            name taken by another env.
    """
    spec = confounded_spec(
        name,
        env_id,
        train,
        test,
        reward_fn=reward_fn,
        done_fn=done_fn,
        max_episode_steps=max_episode_steps,
        **kwargs,
    )
    existing = gym.registry.get(spec.id)
    if existing is not None:
        if existing.entry_point != ENTRY_POINT:
            raise ValueError(
                f"name={spec.id!r} is taken by another env ({existing.entry_point}); pick another "
                f"{NAMESPACE}/ id"
            )
        if (existing.kwargs, existing.max_episode_steps) == (spec.kwargs, spec.max_episode_steps):
            return spec.id
        del gym.registry[spec.id]
    gym.register(
        id=spec.id,
        entry_point=ENTRY_POINT,
        nondeterministic=spec.nondeterministic,
        max_episode_steps=spec.max_episode_steps,
        kwargs=spec.kwargs,
    )
    return spec.id


def is_registered_confounded(env_id: object) -> bool:
    """Whether ``env_id`` was registered by :func:`register_confounded` in this process."""
    if not isinstance(env_id, str):
        return False
    spec = gym.registry.get(env_id)
    return spec is not None and spec.entry_point == ENTRY_POINT
