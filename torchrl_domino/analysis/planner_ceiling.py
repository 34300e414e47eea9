"""The planner's ceiling: the model-based runs' CEM planning, through the true simulator instead of a model.

A model-based run's return is bounded by what its planner earns with a perfect model. This module
measures that bound: one episode in a fixed setting of a domino MuJoCo env, acting at each step with
the first action of a CEM plan (MPC) whose objective is the real simulator's return. At every step the
env's exact MuJoCo state is captured (:class:`~torchrl_domino.analysis.simulator.MujocoState`), every
candidate action sequence is played from it for the horizon, its env rewards summed until a
termination, and that is the objective given to the project's
:func:`~torchrl_domino.planners.optimizer.cem_optimize`; the episode then takes the plan's first action
in the env, which the scoring left untouched.

Everything else is :class:`~torchrl_domino.planners.ContextCEMPlanner`'s: the plan starts from the
middle of the action bounds at the episode's start, each call starts at variance ``init_var``, the
final mean shifted by one step (its new last step the middle) warm-starts the next call, and the sizes
default to ``budget=paper``'s (horizon 30, population 200, 50 elites, 5 iterations, momentum 0.1,
``init_var`` 0.25). One env step of the episode costs ``iterations × population × horizon`` simulated
env steps (30,000 at the paper's sizes).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.envs.registration import load_env_creator
from torch import Tensor
from tqdm.auto import tqdm

import domino_envs
from torchrl_domino.analysis.loading import AnalysisError
from torchrl_domino.analysis.simulator import SCORERS, MujocoState, is_mujoco, make_scorer
from torchrl_domino.planners.optimizer import Objective, cem_optimize
from torchrl_domino.training.config.checks import compose_config, group_options
from torchrl_domino.utils.checks import check_positive_ints


@dataclass(frozen=True)
class CEMSettings:
    """:class:`~torchrl_domino.planners.ContextCEMPlanner`'s CEM sizes; the defaults are ``budget=paper``'s
    (``recipes/planner/cem.yaml`` with ``recipes/algo_budget/mb_paper.yaml``)."""

    horizon: int = 30
    population: int = 200
    num_elites: int = 50
    iterations: int = 5
    momentum: float = 0.1
    init_var: float = 0.25

    def check(self) -> None:
        """One-line :class:`AnalysisError` for a size the planner would refuse."""
        check_positive_ints(
            error=AnalysisError,
            horizon=self.horizon,
            population=self.population,
            num_elites=self.num_elites,
            iterations=self.iterations,
        )
        if self.num_elites > self.population:
            raise AnalysisError(f"num_elites={self.num_elites} must be <= population={self.population}")
        if not 0.0 <= self.momentum < 1.0:
            raise AnalysisError(f"momentum={self.momentum} must be in [0, 1)")
        if not self.init_var > 0:
            raise AnalysisError(f"init_var={self.init_var} must be > 0")

    def env_steps_per_step(self) -> int:
        """Simulated env steps behind one action: every candidate of every iteration, a horizon each."""
        return self.iterations * self.population * self.horizon


@dataclass(frozen=True)
class CeilingEpisode:
    """One episode's return, its return per step (over ``episode_len``, the steps asked for, so a
    terminated episode is not credited with steps it did not play), the seconds it took, how many steps
    it played and whether it ended at a termination."""

    episode_return: float
    return_per_step: float
    seconds: float
    steps: int
    terminated: bool


def make_mujoco_env(env_id: str, gym_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """The unwrapped env of the domino id ``env_id`` (``gym_kwargs`` to ``gymnasium.make``); a one-line
    :class:`AnalysisError` for an unknown id or an env that is not a MuJoCo one."""
    try:
        domino_envs.check_env_id(env_id)
    except ValueError as error:
        raise AnalysisError(str(error)) from None
    env = gym.make(env_id, **dict(gym_kwargs or {})).unwrapped
    if not is_mujoco(env):
        env.close()
        raise AnalysisError(
            f"{env_id} is not a MuJoCo env: the ceiling restores a MuJoCo simulator's exact state; "
            f"choose one of {', '.join(mujoco_env_ids())}"
        )
    return env


def mujoco_env_ids() -> list[str]:
    """The domino ids whose env is a gymnasium ``MujocoEnv``."""
    return [
        spec.env_id
        for spec in domino_envs.ENV_SPECS
        if issubclass(load_env_creator(spec.entry_point), MujocoEnv)
    ]


def real_objective(scorer, state: np.ndarray) -> Objective:
    """CEM's objective from the simulator state ``state``: candidates ``[1, P, T, a]`` -> their real
    returns ``[1, P]`` (float64), summed over the horizon until a termination."""

    def objective(candidates: Tensor) -> Tensor:
        plans = candidates[0].numpy()  # float32, as the planner's actions reach the env
        return torch.from_numpy(scorer.returns(state, plans)[:, -1])[None]

    return objective


def ceiling_episode(
    env_id: str,
    setting: Mapping[str, float],
    episode_len: int = 200,
    cem: CEMSettings = CEMSettings(),
    seed: int = 0,
    scorer: str = "auto",
    threads: int = 1,
    gym_kwargs: Mapping[str, Any] | None = None,
    progress: bool = True,
    description: str = "planning through the simulator",
) -> CeilingEpisode:
    """One episode of ``episode_len`` steps of ``env_id`` in ``setting``, each action planned by CEM
    through the real simulator (the module docstring).

    ``seed`` seeds the episode's initial state (``env.reset(seed=seed)``) and the CEM samples
    (``torch.Generator``), the same in every setting: the same seed gives the same return.
    ``scorer`` is how candidates are played (:func:`~torchrl_domino.analysis.simulator.make_scorer`:
    ``rollout`` on ``threads`` threads or ``step``, the same numbers; ``auto``: ``rollout`` where the env
    allows it). A tqdm bar counts the steps unless ``progress`` is false.
    """
    cem.check()
    check_positive_ints(error=AnalysisError, episode_len=episode_len, threads=threads)
    if scorer not in SCORERS:
        raise AnalysisError(f"scorer={scorer!r} is not one of {', '.join(SCORERS)}")
    env = make_mujoco_env(env_id, gym_kwargs)
    try:
        env.reset(seed=seed, options={"confounders": dict(setting)})
        simulator = MujocoState(env)
        scoring = make_scorer(env, scorer, threads)
        low = torch.as_tensor(env.action_space.low).float()
        high = torch.as_tensor(env.action_space.high).float()
        middle = ((low + high) / 2).expand(1, cem.horizon, -1)
        mean = middle.clone()  # an episode's first plan starts from the middle of the bounds
        generator = torch.Generator().manual_seed(seed)
        total, steps, terminated = 0.0, 0, False
        start = time.perf_counter()
        try:
            for _ in tqdm(range(episode_len), desc=description, leave=False, disable=not progress):
                state = simulator.capture()
                mean = cem_optimize(
                    real_objective(scoring, state),
                    mean,
                    cem.init_var,
                    low,
                    high,
                    population=cem.population,
                    num_elites=cem.num_elites,
                    iterations=cem.iterations,
                    momentum=cem.momentum,
                    generator=generator,
                )
                _, reward, terminated, _, _ = env.step(mean[0, 0].numpy())
                total += reward
                steps += 1
                mean = torch.cat([mean[:, 1:], middle[:, :1]], dim=1)  # the planner's warm start
                if terminated:
                    break
        finally:
            scoring.close()
        seconds = time.perf_counter() - start
    finally:
        env.close()
    return CeilingEpisode(
        episode_return=float(total),
        return_per_step=float(total) / episode_len,
        seconds=seconds,
        steps=steps,
        terminated=bool(terminated),
    )


def budget_config(budget: str, env_name: str):
    """``budget``'s model-based config of the env: the planner's sizes, evaluation counts, evaluation
    episode length and the env's physics options (``env.mass_scales``)."""
    if f"mb_{budget}" not in group_options("algo_budget"):
        model_based = [o.removeprefix("mb_") for o in group_options("algo_budget") if o.startswith("mb_")]
        raise AnalysisError(
            f"--budget={budget} is not a model-based budget; choose one of {', '.join(model_based)}"
        )
    env = [f"env={env_name}"] if env_name in group_options("env") else []
    return compose_config(["algo=mb", f"budget={budget}", *env, "logger=none"])
