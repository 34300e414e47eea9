"""How well a PPO run's critic predicts the returns of its own policy: the explained variance of V.

Loads each run's last checkpoint (``torchrl_domino.analysis.load_run``), collects ``--batches`` fresh
batches with its stochastic actor on the train settings (the run's own collection env, seeded by
``--seed``), computes GAE with its critic, and prints, per run: 1 − Var[target − V] / Var[target]
(``explained_variance``: 1 when V predicts the λ-returns, 0 when it does no better than their mean), the
targets' std and the value error's mean absolute size. A run made with ``algo.scale_rewards`` is scored
on the rewards its critic learnt, divided by its reward scaler's std; the raw returns' std is shown
beside it.

    python benchmarks/critic_fit.py benchmarks/runs/ppo_paper_raw/*pendulum*/
    python benchmarks/critic_fit.py benchmarks/runs/ppo_paper/*pendulum*/ --batches 10
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_domino.analysis.critic_fit import critic_fit
from torchrl_domino.utils.machine import machine_header


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument(
        "--batches", type=int, default=5, help="fresh batches per run (each rollout_len × num_envs)"
    )
    parser.add_argument("--seed", type=int, default=12345)
    args = parser.parse_args()
    print(machine_header())
    columns = (
        "scaled rewards",
        "explained variance",
        "target std",
        "reward std (raw, per step)",
        "abs(target − V)",
    )
    print(f"| run | {' | '.join(columns)} |")
    print("|---|---|---|---|---|---|")
    for run_dir in args.run_dirs:
        fit = critic_fit(run_dir, args.batches, args.seed)
        print(
            f"| {run_dir.name} | {'yes' if fit['scaled'] else 'no'} | {fit['explained_variance']:.3f} "
            f"| {fit['target_std']:.3g} | {fit['reward_std']:.3g} | {fit['abs_error']:.3g} |"
        )


if __name__ == "__main__":
    main()
