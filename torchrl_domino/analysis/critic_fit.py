"""How well a PPO run's critic predicts the returns of its own policy: the explained variance of V on
fresh rollouts, in the unit the critic learnt. ``benchmarks/critic_fit.py`` is its command line.
"""

from __future__ import annotations

from pathlib import Path

import torch

from torchrl_domino.analysis.loading import load_run
from torchrl_domino.training.ppo.update import explained_variance


def critic_fit(run_dir: Path, batches: int, seed: int) -> dict[str, float]:
    """Whether ``run_dir`` scaled its rewards, and its critic's explained variance, target std, raw
    reward std and mean |target − V| over ``batches`` fresh batches."""
    run = load_run(run_dir)
    trainer = run.trainer
    torch.manual_seed(seed)
    env = trainer.collection_env()
    env.set_seed(seed)
    collector = trainer.collector(env, batches)
    scale = trainer.return_scaler.scale if trainer.return_scaler is not None else 1.0  # the critic's unit
    rows = []
    for batch in collector:
        raw_std = float(batch["next", "reward"].std())
        batch.set(("next", "reward"), batch["next", "reward"] / scale)
        with torch.no_grad():
            trainer.advantage(batch)
        residual = (batch["value_target"] - batch["state_value"]).abs().mean()
        rows.append((explained_variance(batch), float(batch["value_target"].std()), raw_std, float(residual)))
    collector.shutdown(close_env=False)
    run.close()
    ev, target_std, reward_std, error = (sum(column) / len(rows) for column in zip(*rows, strict=True))
    return {
        "scaled": trainer.return_scaler is not None,
        "explained_variance": ev,
        "target_std": target_std,
        "reward_std": reward_std,
        "abs_error": error,
    }
