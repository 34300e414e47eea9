"""A model-based budget: one-line errors for those Algorithm 1's loop cannot run, before any work
starts, and the settings its evaluations run."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from torchrl_domino.training.collection import check_contrastive_collection
from torchrl_domino.training.envs import DominoEnvFactory
from torchrl_domino.utils.checks import check_positive_ints


def check_model_based_budget(
    env_factory: DominoEnvFactory,
    iterations: int,
    trajectories_per_iteration: int,
    epochs: int,
    future_len: int,
    episodes_per_setting: int,
    collect_chunk: int,
    contrastive: bool,
    prediction_horizon: int = 1,
) -> None:
    """Refuses a non-positive count, episodes shorter than one training window, a ``collect_chunk``
    below ``episode_len`` that does not divide it (an iteration's episodes fill whole collector
    batches), and, for InfoNCE (``contrastive``), an iteration with fewer than two settings."""
    check_positive_ints(
        "algo.",
        iterations=iterations,
        trajectories_per_iteration=trajectories_per_iteration,
        epochs=epochs,
        future_len=future_len,
        episodes_per_setting=episodes_per_setting,
        collect_chunk=collect_chunk,
        prediction_horizon=prediction_horizon,
    )
    episode_len = env_factory.episode_len
    window = env_factory.history_len + future_len
    if episode_len < window:
        raise ValueError(
            f"env.episode_len={episode_len} is too short for one training window: it must be "
            f">= history_len + future_len = {env_factory.history_len} + {future_len} = {window}"
        )
    if collect_chunk < episode_len and episode_len % collect_chunk:
        raise ValueError(
            f"algo.collect_chunk={collect_chunk} must divide env.episode_len={episode_len} or be >= it: "
            "an iteration's episodes fill whole collector batches"
        )
    if contrastive:
        check_contrastive_collection(
            "algo.trajectories_per_iteration", trajectories_per_iteration, episodes_per_setting
        )


def evaluation_plan(
    settings: Callable[[int | None, int | None], dict[str, list[Any]]],
    eval_train_settings: int | None,
    eval_test_settings: int | None,
    interim_eval_train_settings: int | None,
    interim_eval_test_settings: int | None,
) -> dict[str, dict[str, list[Any]]]:
    """The settings per split of the last iteration's evaluation (``"final"``) and of the others'
    (``"interim"``), from ``settings(train_count, test_count)``
    (:meth:`~torchrl_domino.training.trainer.Trainer.settings`); an interim count of ``None`` is
    as many as the last. Refuses a count that is neither positive nor ``None`` (all settings)."""
    check_positive_ints(
        "algo.",
        or_none="or null (all settings)",
        eval_train_settings=eval_train_settings,
        eval_test_settings=eval_test_settings,
        interim_eval_train_settings=interim_eval_train_settings,
        interim_eval_test_settings=interim_eval_test_settings,
    )
    interim_train = (
        eval_train_settings if interim_eval_train_settings is None else interim_eval_train_settings
    )
    interim_test = eval_test_settings if interim_eval_test_settings is None else interim_eval_test_settings
    return {
        "final": settings(eval_train_settings, eval_test_settings),
        "interim": settings(interim_train, interim_test),
    }


def evaluation_episode_len(eval_episode_len: int | None, episode_len: int) -> int:
    """The evaluation episodes' length: ``episode_len`` for ``None``, else a positive count up to it."""
    if eval_episode_len is None:
        return episode_len
    check_positive_ints("algo.", or_none="or null (env.episode_len)", eval_episode_len=eval_episode_len)
    if eval_episode_len > episode_len:
        raise ValueError(
            f"algo.eval_episode_len={eval_episode_len} is longer than env.episode_len={episode_len}: "
            "the evaluation plays the first steps of an episode; choose at most that, or null"
        )
    return eval_episode_len
