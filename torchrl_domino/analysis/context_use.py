"""Does a PPO policy use its context? Its return with the true context against a context it was not
given (:data:`WAYS`: zero, another setting's, clipped into the train range for the oracle).
``benchmarks/context_use.py`` is its command line.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential

from torchrl_domino import keys
from torchrl_domino.analysis.loading import load_run
from torchrl_domino.modules.oracle_encoder import OracleContextEncoder

WAYS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "true": lambda context: context,
    "zero": torch.zeros_like,
    "rolled": lambda context: context.roll(context.shape[0] // 2, dims=0),
    "clipped": lambda context: context.clamp(-1.0, 1.0),
}


ORACLE_ONLY = ("clipped",)  # a learned context has no train range to clip into


def ways_for(encoder: object) -> list[str]:
    """The ways of :data:`WAYS` that mean something for ``encoder`` (``None``: plain PPO, ``true`` only)."""
    if encoder is None:
        return ["true"]
    oracle = isinstance(encoder, OracleContextEncoder)
    return [way for way in WAYS if oracle or way not in ORACLE_ONLY]


def with_context_replaced(actor: TensorDictModule, way: str) -> Callable[[TensorDictBase], TensorDictBase]:
    """``actor`` reading the context replaced the ``way`` of :data:`WAYS` (``context [S, N, m]``, one row
    per evaluated setting)."""
    if way == "true":
        return actor
    replace = TensorDictModule(WAYS[way], in_keys=[keys.CONTEXT], out_keys=[keys.CONTEXT])
    return TensorDictSequential(replace, actor)


def context_use(run_dir: Path, episodes: int, seed: int) -> dict[str, dict[str, tuple[float, float]]]:
    """``{way: {split: (mean return, its standard error over episodes)}}`` of ``run_dir``'s policy."""
    run = load_run(run_dir)
    trainer = run.trainer
    env = trainer.evaluation_env()
    ways = ways_for(trainer.encoder)
    scores = {}
    for way in ways:
        policy = with_context_replaced(trainer.actor, way)
        per_episode: dict[str, list[float]] = {"train": [], "test": []}
        for episode in range(episodes):
            results = trainer.evaluate_policy(
                env,
                policy,
                trainer.evaluated_settings["train"],
                trainer.evaluated_settings["test"],
                seed=seed + episode,
            )
            for split in per_episode:
                per_episode[split].append(
                    statistics.mean(r.episode_return for r in results if r.split == split)
                )
        scores[way] = {
            split: (
                statistics.mean(values),
                statistics.stdev(values) / len(values) ** 0.5 if len(values) > 1 else 0.0,
            )
            for split, values in per_episode.items()
        }
    run.close()
    return scores
