"""Which of a PPO run's evaluations play every evaluated setting, and which play a few (issue 50).

The paper evaluates every 10,000 steps (App. D.2). On HalfCheetah's 5M steps that is 500 evaluations of
24 settings × 1000 steps, 2.4× the env steps the run trains on. So by default most evaluations are
*interim*: a few settings (``interim_eval_train_settings`` + ``interim_eval_test_settings``, spread over
the full set's, so every full evaluation plays them too). Every ``full_eval_every``-th evaluation and
the last ``full_eval_last`` are *full*: every evaluated setting. The tables read full evaluations only
(:class:`~torchrl_domino.reporting.report.Metric`; their "last 5 evals" are the last 5 full ones, which
``full_eval_last = 5`` makes the run's last 5), and every evaluation records the interim settings' mean
(``eval/<split>/tracked_return``), the one curve every evaluation can draw. ``full_eval_every = 1`` is
the paper's schedule to the letter.

The schedule is a function of the budget alone, so a resumed run makes the uninterrupted one's choices.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from torchrl_domino.training.envs import spread_indices
from torchrl_domino.utils.checks import check_positive_ints


def updates_to_resume_point(
    frames: int, next_eval_frames: int, total_frames: int, frames_per_batch: int
) -> int:
    """Updates from ``frames`` to the next resume point: the first to reach ``next_eval_frames`` (at least
    one), or the budget's last."""
    to_evaluation = math.ceil((next_eval_frames - frames) / frames_per_batch)
    return min(max(to_evaluation, 1), (total_frames - frames) // frames_per_batch)


def evaluation_frames(total_frames: int, frames_per_batch: int, eval_every: int) -> list[int]:
    """The frames at which a run evaluates, as :class:`~torchrl_domino.training.ppo.trainer.PPOTrainer`
    walks them: after its first update, then every ``eval_every`` frames (rounded up to whole updates),
    and at the budget's last update."""
    frames, next_eval, schedule = 0, 0, []
    while total_frames - frames >= frames_per_batch:
        frames += (
            updates_to_resume_point(frames, next_eval, total_frames, frames_per_batch) * frames_per_batch
        )
        next_eval = frames + eval_every
        schedule.append(frames)
    return schedule


@dataclass(frozen=True)
class EvaluationSchedule:
    """Full or interim, per evaluation, and where the interim settings sit among the full ones.

    Args:
        evaluations: how many evaluations the run makes (``len(evaluation_frames(...))``).
        full_eval_every: every this-many-th evaluation is full (1: all of them).
        full_eval_last: the run's last this-many evaluations are full (≥ 1: the last always is).
        interim_positions: per split, the indices of the interim settings in the full set's list.
    """

    evaluations: int
    full_eval_every: int
    full_eval_last: int
    interim_positions: dict[str, list[int]]

    @classmethod
    def build(
        cls,
        full_settings: dict[str, Sequence[Any]],
        evaluations: int,
        full_eval_every: int,
        full_eval_last: int,
        interim_eval_train_settings: int | None,
        interim_eval_test_settings: int | None,
    ) -> EvaluationSchedule:
        """The schedule over ``full_settings`` (``{"train": [...], "test": [...]}``); an interim count of
        ``None`` is the full set's."""
        check_schedule(
            full_eval_every, full_eval_last, interim_eval_train_settings, interim_eval_test_settings
        )
        counts = {"train": interim_eval_train_settings, "test": interim_eval_test_settings}
        positions = {split: spread_indices(len(full_settings[split]), counts[split]) for split in counts}
        return cls(evaluations, full_eval_every, full_eval_last, positions)

    def is_full(self, index: int) -> bool:
        """Whether the run's ``index``-th evaluation (from 0) plays every evaluated setting."""
        return (index + 1) % self.full_eval_every == 0 or index >= self.evaluations - self.full_eval_last

    def interim(self, full_settings: dict[str, Sequence[Any]]) -> dict[str, list[Any]]:
        """The interim settings, per split, picked out of ``full_settings``."""
        return {split: [full_settings[split][i] for i in at] for split, at in self.interim_positions.items()}

    def tracked(self, full_results: Sequence[Any]) -> list[Any]:
        """The interim settings' entries of a full evaluation's ``full_results`` (train then test, as
        its settings), in the order an interim evaluation gives them."""
        train = len(full_results) - self._test_count(full_results)
        return [full_results[i] for i in self.interim_positions["train"]] + [
            full_results[train + i] for i in self.interim_positions["test"]
        ]

    @staticmethod
    def _test_count(full_results: Sequence[Any]) -> int:
        return sum(1 for result in full_results if result.split == "test")


def check_schedule(
    full_eval_every: int,
    full_eval_last: int,
    interim_eval_train_settings: int | None,
    interim_eval_test_settings: int | None,
) -> None:
    """Refuses a schedule value that is not a positive int (the interim counts: or ``None``) by name."""
    check_positive_ints("algo.", full_eval_every=full_eval_every, full_eval_last=full_eval_last)
    check_positive_ints(
        "algo.",
        or_none="or null (as many as a full evaluation)",
        interim_eval_train_settings=interim_eval_train_settings,
        interim_eval_test_settings=interim_eval_test_settings,
    )
