"""Parts of Algorithm 1 as functions of their parts: the planner built on a context model, the gradient
steps of an iteration, and the planner's evaluation (:class:`~torchrl_domino.training.ModelBasedTrainer`
runs them in its loop)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torchrl.envs import EnvBase
from tqdm import tqdm

from torchrl_domino.data import ContextBatchSampler, positive_other_episode
from torchrl_domino.objectives import ContextModel
from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.training.context_updater import ContextModelUpdater
from torchrl_domino.training.envs import EnvInfo
from torchrl_domino.training.evaluation import SettingResult, evaluate_settings


def build_planner(
    planner_factory: Callable[..., ContextCEMPlanner],
    model: ContextModel,
    info: EnvInfo,
    generator: torch.Generator,
) -> ContextCEMPlanner:
    """The CEM policy over ``model``'s dynamics and context encoder, scoring imagined transitions with the
    env's exact ``reward_fn``/``done_fn`` (``planner_factory``: the recipe's ``planner``, a Hydra partial)."""
    return planner_factory(
        model.dynamics,
        info.reward_fn,
        torch.tensor(info.action_low),
        torch.tensor(info.action_high),
        context_encoder=model.context_encoder,
        done_fn=info.done_fn,
        generator=generator,
    )


def train_steps(
    sampler: ContextBatchSampler,
    updater: ContextModelUpdater,
    steps: int,
    where: str,
    progress: bool = True,
) -> dict[str, float]:
    """``steps`` updater steps on sampled batches: each loss's mean over them (``train/<name>``), with
    the batches' ``positive_other_episode`` share when they are contrastive. ``where`` names the step
    in the progress bar and in a ``NonFiniteLossError``."""
    sums: dict[str, float] = {}
    for _ in tqdm(range(steps), desc=f"{where}: training", disable=not progress, leave=False):
        batch = sampler.sample()
        losses = updater.step(batch, where=where)
        if sampler.contrastive:
            losses["positive_other_episode"] = positive_other_episode(batch)
        for name, value in losses.items():
            sums[name] = sums.get(name, 0.0) + value
    return {f"train/{name}": total / max(steps, 1) for name, total in sums.items()}


def evaluate_planner(
    env: EnvBase,
    planner: ContextCEMPlanner,
    model: ContextModel,
    settings: dict[str, list[Any]],
    confounder_names: Sequence[str],
    episode_len: int,
    prediction_horizon: int,
    seed: int,
    progress: bool = True,
    description: str = "evaluating",
) -> list[SettingResult]:
    """:func:`~torchrl_domino.training.evaluation.evaluate_settings` of ``planner`` in ``env``, one env
    per setting of ``settings["train"] + settings["test"]``, seeded with ``seed`` (the same initial
    states at every iteration), from no warm-start plan and leaving none; the prediction errors use
    the planner's head choice when it is adaptive."""
    env.set_seed(seed)
    planner.reset_plans()
    split_of = ["train"] * len(settings["train"]) + ["test"] * len(settings["test"])
    results = evaluate_settings(
        env,
        planner,
        split_of,
        confounder_names,
        episode_len,
        model.dynamics,
        model.context_encoder,
        prediction_horizon,
        head_selector=planner.select_heads if planner.adaptive else None,
        progress=progress,
        description=f"{description} {len(split_of)} settings",
    )
    planner.reset_plans()
    return results
