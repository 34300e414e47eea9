"""Every run's model scored on the same episodes: is a run's low return its model's error?

A model-based run's own evaluation measures its prediction errors on its own planner's episodes, so two
runs that reach different states are scored on different data. :func:`cross_scores` collects episodes
once per acting run (``policy="run"``: that run's CEM planner; ``"random"``: uniform actions, one set
shared by all) in the same settings and initial states, and scores them with every run's final model
(:func:`~torchrl_domino.analysis.setting_scores`). ``benchmarks/cross_score.py`` is its command line.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

from torchrl_domino.analysis.collecting import choose_settings, collect_episodes, setting_scores
from torchrl_domino.analysis.loading import AnalysisError, LoadedRun

SPLITS = ("train", "test")


@dataclass(frozen=True)
class CrossScore:
    """One split's means over its settings: ``episodes_of``'s episodes scored by ``model_of``'s model."""

    episodes_of: str
    model_of: str
    split: str
    settings: int
    episode_return: float
    one_step_mse: float
    multi_step_mse: float


def _check_one_env(runs: dict[str, LoadedRun]) -> None:
    env_ids = {name: run.cfg.env.env_id for name, run in runs.items()}
    if len(set(env_ids.values())) > 1:
        raise AnalysisError(f"the runs are of different envs ({env_ids}); cross-scoring needs one env")


def cross_scores(
    runs: dict[str, LoadedRun],
    train_settings: int | None = 4,
    test_settings: int | None = 4,
    policy: str = "run",
    seed: int = 0,
    progress: bool = True,
) -> list[CrossScore]:
    """Every run's model on every acting run's episodes (``policy="random"``: one shared set,
    labelled ``random``), one episode per setting, per split."""
    _check_one_env(runs)
    first = next(iter(runs.values()))
    settings = choose_settings(first.info.confounder_space, train_settings, test_settings)
    actors = runs if policy == "run" else {"random": first}
    rows = []
    for actor_name, actor in actors.items():
        episodes = collect_episodes(actor, settings, 1, seed=seed, policy=policy, progress=progress)
        for model_name, scorer in runs.items():
            scores = setting_scores(scorer, episodes)
            for split in SPLITS:
                chosen = [s for s in scores if s.split == split]
                rows.append(
                    CrossScore(
                        episodes_of=actor_name,
                        model_of=model_name,
                        split=split,
                        settings=len(chosen),
                        episode_return=statistics.mean(s.episode_return for s in chosen),
                        one_step_mse=statistics.mean(s.one_step_mse for s in chosen),
                        multi_step_mse=statistics.mean(s.multi_step_mse for s in chosen),
                    )
                )
    return rows
