"""Does a PPO policy use its context? Its return with the true context against a context it was not given.

For each PPO run (its last checkpoint, ``torchrl_domino.analysis.load_run``), the deterministic actor
plays ``--episodes`` episodes on every setting the run evaluates (train first, then test; each episode
from another start), in up to four ways:

* **true**: the context the run's encoder writes, as in its evaluations;
* **zero**: the context set to 0. For the oracle that is the centre of the train range of every
  confounder (``ConfounderScaling``), so the policy acts as if every setting were the average one;
* **rolled**: each setting gets the context of the setting half the list away (test settings get train
  settings' contexts and the other way round): a context of the right kind, for the wrong dynamics;
* **clipped** (the oracle only): every confounder clipped into its train range, the ``[−1, 1]`` of
  ``ConfounderScaling``. A train setting's context is unchanged; a test setting gets the nearest train
  value of each confounder. This is the oracle that never extrapolates: trained the same way (its train
  contexts are all in range), so the true-against-clipped gap on test is what extrapolating costs.

If the returns are level, the policy does not use the context, whatever the context holds: a
learned context cannot show its worth through it. Plain PPO (no context) is scored once, as ``true``.
Mean return per split and way, over settings and episodes, with the standard error over episodes.

    python benchmarks/context_use.py benchmarks/runs/ppo_paper/*recipe=ppo_oracle*/ --episodes 5
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential

from torchrl_domino import keys
from torchrl_domino.analysis.loading import load_run
from torchrl_domino.modules.oracle_encoder import OracleContextEncoder
from torchrl_domino.utils.machine import machine_header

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
    env = trainer._evaluation_env_built()
    ways = ways_for(trainer.encoder)
    scores = {}
    for way in ways:
        policy = with_context_replaced(trainer.actor, way)
        per_episode: dict[str, list[float]] = {"train": [], "test": []}
        for episode in range(episodes):
            results = trainer.evaluate_policy(
                env, policy, trainer._train_settings, trainer._test_settings, seed=seed + episode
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=5, help="episodes per setting and way")
    parser.add_argument("--seed", type=int, default=777, help="the first episode's env seed")
    args = parser.parse_args()
    print(machine_header())
    print("| run | context | train return | test return |")
    print("|---|---|---|---|")
    for run_dir in args.run_dirs:
        for way, splits in context_use(run_dir, args.episodes, args.seed).items():
            cells = " | ".join(f"{mean:.0f} ± {error:.0f}" for mean, error in splits.values())
            print(f"| {run_dir.name} | {way} | {cells} |")


if __name__ == "__main__":
    main()
