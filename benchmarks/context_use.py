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
from pathlib import Path

from torchrl_domino.analysis.context_use import context_use
from torchrl_domino.utils.machine import machine_header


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
