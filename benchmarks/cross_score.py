"""Is a run's low return its model's error? Score every run's model on the same episodes.

A model-based run's own evaluation measures its prediction errors on its own planner's episodes, so
two runs that reach different states are scored on different data. This script collects episodes
once per acting run (``--policy run``: that run's CEM planner; ``--policy random``: uniform actions,
one set shared by all) in the same settings and initial states, and scores them with every run's
final model, the function the runs' evaluation uses (:func:`~torchrl_domino.analysis.setting_scores`).
Each row: whose episodes, whose model, split, the episodes' return and the 1-step and
``algo.prediction_horizon``-step MSE.

    python benchmarks/cross_score.py <run_dir> <run_dir> ...             # each run's planner, 4 + 4 settings
    python benchmarks/cross_score.py <run_dir> <run_dir> --policy random --train-settings 8 \
        --test-settings all
    python benchmarks/cross_score.py <run_dir> --planner population=1000 --planner iterations=10

``--planner KEY=VALUE`` replaces a key of every run's saved planner config (CEM's ``population``,
``iterations``, ``horizon``, …) before it acts, to ask whether a trained model earns more with more
search; the run directories are not changed. ``--seed`` draws other initial states and CEM samples
in the same settings: its spread is the return's evaluation noise.

The runs must be of one env (the settings are drawn from its grid). A run directory keeps its
checkpoint (``checkpoints/last.pt``); issue 28's figures in docs/results.md came from here.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from torchrl_domino.analysis.analyze import count_or_all
from torchrl_domino.analysis.cross_score import CrossScore, cross_scores
from torchrl_domino.analysis.loading import (
    POLICIES,
    AnalysisError,
    load_run,
    planner_overrides,
    run_names,
)
from torchrl_domino.training.run.checkpoint import CheckpointError
from torchrl_domino.utils.machine import machine_header, machine_info


def format_table(rows: Sequence[CrossScore]) -> str:
    """A markdown table, a row per (episodes, model, split)."""
    lines = [
        "| episodes of | model of | split | settings | return | 1-step MSE | multi-step MSE |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r.episodes_of} | {r.model_of} | {r.split} | {r.settings} | {r.episode_return:.1f} "
        f"| {r.one_step_mse:.3f} | {r.multi_step_mse:.3f} |"
        for r in rows
    ]
    return "\n".join(lines)


def scores_record(args: argparse.Namespace, planner: dict, machine: dict, rows: Sequence[CrossScore]) -> dict:
    """What ``--out`` writes: the rows beside everything that made them, so that a saved file says
    which runs, settings, seed and planner overrides its figures came from, and on which machine."""
    return {
        "run_dirs": [str(d) for d in args.run_dirs],
        "policy": args.policy,
        "train_settings": args.train_settings,
        "test_settings": args.test_settings,
        "seed": args.seed,
        "planner": planner,
        "machine": machine,
        "rows": [asdict(r) for r in rows],
    }


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", help="model-based run directories (one env)")
    parser.add_argument("--policy", choices=POLICIES, default="run", help="whose actions (default: run)")
    parser.add_argument("--train-settings", type=count_or_all, default=4, help="or 'all' (default 4)")
    parser.add_argument("--test-settings", type=count_or_all, default=4, help="or 'all' (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="initial states and actions")
    parser.add_argument(
        "--planner",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="replace a key of every run's planner config (repeatable), e.g. population=1000",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="also write the rows, with what made them, as JSON here"
    )
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    machine = machine_info()
    print(machine_header(machine))
    runs = {}
    try:
        planner = planner_overrides(args.planner)
        if planner:
            print("planner overrides: " + ", ".join(f"{k}={v}" for k, v in planner.items()))
        for name, run_dir in zip(run_names(args.run_dirs), args.run_dirs, strict=True):
            run = load_run(run_dir, planner)
            if run.dynamics is None:
                raise AnalysisError(f"{run_dir} is a {run.kind} run; cross-scoring needs a model")
            runs[name] = run
        rows = cross_scores(
            runs, args.train_settings, args.test_settings, args.policy, args.seed, not args.no_progress
        )
    except (AnalysisError, CheckpointError) as error:
        raise SystemExit(f"error: {error}") from None
    finally:
        for run in runs.values():
            run.close()
    print(format_table(rows))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(scores_record(args, planner, machine, rows), indent=1))
        print(f"rows: {args.out}")


if __name__ == "__main__":
    main()
