"""Does a run's model rank candidate plans as the real env does? Predicted against real plan returns.

At states that each run's own planner visits (episodes collected as in ``cross_score.py``), candidate
30-step plans (the planner's CEM plan, the actions it really took, noisy copies of the CEM plan, random
plans) are scored by the run's model, as its planner scores them, and executed open-loop in the real
simulator restored to the same state (:mod:`torchrl_domino.analysis.plan_ranking`). Per run, split and
horizon prefix: the mean Spearman correlation of predicted and real returns over the candidates, the
regret of the model's pick (best real return less the real return of the model's best), the CEM plan's
optimism (predicted less real return) and real return, and the best candidate's real return. A second
table gives each kind of candidate's mean predicted and real return at the longest horizon, a third
the executed plan's overestimate there (± its standard error over the states); ``cross_run.py
overestimate`` correlates that with the runs' returns.

    python benchmarks/plan_ranking.py <run_dir> <run_dir> ...          # 2 + 2 settings, 4 states each
    python benchmarks/plan_ranking.py <run_dir> --train-settings 4 --test-settings 4 --horizons 5 10 30
    python benchmarks/plan_ranking.py <run_dir> --planner population=600 --out ranking.json

Needs a MuJoCo env whose observation is its simulator state less the root position (HalfCheetah, Ant);
the restore's largest error on the episodes' own next step is printed (float32 observations: ~1e-6).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from torchrl_domino.analysis.analyze import count_or_all
from torchrl_domino.analysis.collecting import choose_settings, collect_episodes
from torchrl_domino.analysis.loading import AnalysisError, load_run, planner_overrides, run_names
from torchrl_domino.analysis.plan_ranking import (
    PlanCandidates,
    RankingSummary,
    StateRanking,
    executed_overestimate,
    rank_plans,
    summarize,
)
from torchrl_domino.training.run.checkpoint import CheckpointError
from torchrl_domino.utils.machine import machine_header, machine_info


def summary_table(results: dict[str, list[RankingSummary]]) -> str:
    lines = [
        "| run | split | horizon | states | Spearman | regret | CEM optimism | CEM real | best real |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {name} | {s.split} | {s.horizon} | {s.states} | {s.spearman:.2f} | {s.regret:.2f} "
        f"| {s.cem_optimism:+.2f} | {s.cem_real:.2f} | {s.best_real:.2f} |"
        for name, summaries in results.items()
        for s in summaries
    ]
    return "\n".join(lines)


def kind_table(rankings: dict[str, list[StateRanking]]) -> str:
    """Each candidate kind's mean predicted / real return at the longest horizon, per run and split."""
    lines = ["| run | split | kind | predicted | real |", "|---|---|---|---|---|"]
    for name, rows in rankings.items():
        for split in dict.fromkeys(r.split for r in rows):
            chosen = [r for r in rows if r.split == split]
            kinds = chosen[0].kinds
            for kind in dict.fromkeys(kinds):
                columns = [i for i, k in enumerate(kinds) if k == kind]
                predicted = np.mean([r.predicted[-1][columns].mean() for r in chosen])
                real = np.mean([r.real[-1][columns].mean() for r in chosen])
                lines.append(f"| {name} | {split} | {kind} | {predicted:.2f} | {real:.2f} |")
    return "\n".join(lines)


def overestimate_table(rankings: dict[str, list[StateRanking]]) -> str:
    """The executed plan's mean predicted and real return and the overestimate (± its standard error
    over the states) at the longest horizon, per run and split."""
    lines = ["| run | split | horizon | predicted | real | overestimate |", "|---|---|---|---|---|---|"]
    for name, rows in rankings.items():
        for o in executed_overestimate(rows, max(rows[0].horizons)):
            lines.append(
                f"| {name} | {o.split} | {o.horizon} | {o.predicted:.1f} | {o.real:.1f} "
                f"| {o.overestimate:+.1f} ± {o.standard_error:.1f} |"
            )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", help="model-based run directories")
    parser.add_argument("--train-settings", type=count_or_all, default=2, help="or 'all' (default 2)")
    parser.add_argument("--test-settings", type=count_or_all, default=2, help="or 'all' (default 2)")
    parser.add_argument("--states-per-episode", type=int, default=4)
    parser.add_argument("--horizons", type=int, nargs="+", default=[5, 10, 30])
    parser.add_argument("--seed", type=int, default=0, help="initial states, CEM samples, candidates")
    parser.add_argument(
        "--planner",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="replace a key of every run's planner config (repeatable)",
    )
    parser.add_argument("--out", type=Path, default=None, help="also write every state's returns as JSON")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    machine = machine_info()
    print(machine_header(machine))
    summaries, rankings = {}, {}
    try:
        planner = planner_overrides(args.planner)
        for name, run_dir in zip(run_names(args.run_dirs), args.run_dirs, strict=True):
            run = load_run(run_dir, planner)
            try:
                settings = choose_settings(run.info.confounder_space, args.train_settings, args.test_settings)
                episodes = collect_episodes(run, settings, 1, args.seed, "run", not args.no_progress)
                rows = rank_plans(
                    run,
                    episodes,
                    args.states_per_episode,
                    args.horizons,
                    PlanCandidates(),
                    args.seed,
                    not args.no_progress,
                )
            finally:
                run.close()
            rankings[name], summaries[name] = rows, summarize(rows)
    except (AnalysisError, CheckpointError) as error:
        raise SystemExit(f"error: {error}") from None
    print(summary_table(summaries))
    print()
    print(kind_table(rankings))
    print()
    print(overestimate_table(rankings))
    worst = max(s.restore_error for rows in summaries.values() for s in rows)
    print(f"largest restore error on a recorded next observation: {worst:.2e}")
    if args.out is not None:
        record = {
            "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            "planner": planner,
            "machine": machine,
            "summaries": {name: [asdict(s) for s in rows] for name, rows in summaries.items()},
            "states": {
                name: [
                    {**asdict(r), "predicted": r.predicted.tolist(), "real": r.real.tolist()} for r in rows
                ]
                for name, rows in rankings.items()
            },
        }
        args.out.write_text(json.dumps(record, indent=1))
        print(f"states: {args.out}")


if __name__ == "__main__":
    main()
