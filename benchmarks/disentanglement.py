"""Does each DOMINO head track one confounder? Per-head probe R² on Pendulum-m-l, N = 2.

The paper claims (Sec. 5.4, Appendix F) that each disentangled context vector follows one confounder.
This script trains the DOMINO preset (N = 2 heads, one per confounder) on random-action Pendulum-m-l
data from the train settings, exactly as ``tests/test_learning.py`` does, then fits a ridge probe from
each head alone to (mass, length) on training episodes and scores it on held-out episodes. Disentangled
heads would give a matrix with one high entry per row and per column.

It runs the cross estimators side by side on the same data: the paper's unclamped objective
(``cross_estimator=paper``), the estimates floored at 0 (``floor``) and CLUB's upper bound (``club``).
The last lines print each variant's matrix in one row: ``per_head_r2[<variant>]=...``.

    python benchmarks/disentanglement.py            # 2400 steps per variant, ~6 min on 2 cores
    python benchmarks/disentanglement.py --quick    # 600 steps per variant, ~1.5 min
"""

from __future__ import annotations

import argparse

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.analysis.probing import ProbeResult, collect_random_episodes, train_and_probe
from torchrl_domino.utils.machine import machine_header

ENV_ID = "domino_envs/Pendulum-m-l-v0"
NAMES = ("mass", "length")


def format_matrix(result: ProbeResult) -> str:
    header = "          " + "".join(f"{name:>10}" for name in result.names)
    rows = [header]
    for head, values in enumerate(result.per_head.tolist()):
        rows.append(f"  head {head}  " + "".join(f"{v:>10.3f}" for v in values))
    rows.append("  all     " + "".join(f"{v:>10.3f}" for v in result.all_heads.tolist()))
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2400)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="600 steps per variant")
    args = parser.parse_args()
    print(machine_header())
    steps = 600 if args.quick else args.steps
    train_data = collect_random_episodes(ENV_ID, 120, 80, seed=args.seed)
    test_data = collect_random_episodes(ENV_ID, 40, 80, seed=args.seed + 1)
    results = {}
    for estimator in ("paper", "floor", "club"):
        experiment = train_and_probe(
            train_data, test_data, NAMES, 3, 1, steps, seed=args.seed, cross_estimator=estimator
        )
        print(f"cross_estimator={estimator}: last losses {experiment.last_losses}")
        results[f"cross_estimator={estimator}"] = experiment.trained
    for variant, result in results.items():
        print(f"\nheld-out R² of a ridge probe, {variant} ({steps} steps):")
        print(format_matrix(result))
    for variant, result in results.items():
        print(f"per_head_r2[{variant}]={[[round(v, 3) for v in row] for row in result.per_head.tolist()]}")


if __name__ == "__main__":
    main()
