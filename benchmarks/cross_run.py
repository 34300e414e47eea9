"""Figures across runs from saved analysis output: margin shares in prediction, overestimate against return.

``shares``: from a ``cross_score.py --out`` file of common episodes (``--policy random``), each
method's mean error over seeds per split and metric, its share of the oracle's margin over no context
(against the reference's mean and against each reference seed alone), Welch's p against no context,
and the paper's claimed pairs (DOMINO − MINO, DOMINO − T-MCL, …) with their p.

``overestimate``: from ``plan_ranking.py --out`` files (one run or several each), every run's
overestimate of its executed plan at ``--horizon`` (mean ± standard error over its states) beside its
last evaluation's return, then per split Spearman's correlation of the two over the runs.

    python benchmarks/cross_run.py shares cs_random.json
    python benchmarks/cross_run.py overestimate pr_oracle0.json pr_mino1.json ... --horizon 30

The run directories that the files name must still hold their summaries (``results.json``): a run's
method, seed and returns are read there.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

from torchrl_domino.analysis.cross_run import (
    ERROR_METRICS,
    MarginShare,
    OverestimatePoint,
    margin_shares,
    overestimate_points,
    rank_correlation,
    run_summaries,
)
from torchrl_domino.analysis.loading import AnalysisError
from torchrl_domino.reporting.comparisons import CLAIMED_PAIRS, welch

SPLITS = ("train", "test")


def _figure(value: float, digits: int = 2) -> str:
    return "—" if math.isnan(value) else f"{value:.{digits}f}"


def shares_table(shares_by: dict[tuple[str, str], list[MarginShare]]) -> str:
    """A row per (split, metric, method): seeds, mean ± std, share, share per reference seed, p."""
    lines = [
        "| split | metric | method | seeds | mean ± std | share of the margin | against each reference seed "
        "| p against the reference |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (split, metric), shares in shares_by.items():
        for s in shares:
            per_seed = ", ".join(_figure(v) for v in s.share_per_reference_seed)
            lines.append(
                f"| {split} | {metric} | {s.method} | {len(s.values)} | {s.mean:.3f} ± {_figure(s.std, 3)} "
                f"| {_figure(s.share)} | {per_seed} | {_figure(s.p_against_reference, 3)} |"
            )
    return "\n".join(lines)


def pairs_table(shares_by: dict[tuple[str, str], list[MarginShare]]) -> str:
    """The claimed pairs present among the methods: the difference of mean errors and Welch's p."""
    lines = ["| split | metric | pair | difference | p |", "|---|---|---|---|---|"]
    for (split, metric), shares in shares_by.items():
        values = {s.method: s.values for s in shares}
        for method, against in CLAIMED_PAIRS:
            if method in values and against in values:
                gap = sum(values[method]) / len(values[method]) - sum(values[against]) / len(values[against])
                p = welch(values[method], values[against])
                lines.append(f"| {split} | {metric} | {method} − {against} | {gap:+.3f} | {_figure(p, 3)} |")
    return "\n".join(lines)


def overestimate_table(points: Sequence[OverestimatePoint], horizon: int) -> str:
    lines = [
        f"| method | seed | split | overestimate at {horizon} steps | last return |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {p.method} | {p.seed} | {p.split} | {p.overestimate:.1f} ± {_figure(p.standard_error, 1)} "
        f"| {p.last_return:.1f} |"
        for p in points
    ]
    return "\n".join(lines)


def _shares(args: argparse.Namespace) -> None:
    record = json.loads(args.cross_score.read_text())
    summaries = run_summaries(record["run_dirs"])
    shares_by = {
        (split, metric): margin_shares(record["rows"], summaries, split, metric, args.target, args.reference)
        for split in SPLITS
        for metric in ERROR_METRICS
    }
    settings = [record[f"{split}_settings"] or "all" for split in SPLITS]  # None: all of the split's
    print(f"{record['policy']} episodes, {settings[0]} train and {settings[1]} test settings")
    print(shares_table(shares_by))
    print()
    print(pairs_table(shares_by))


def _overestimate(args: argparse.Namespace) -> None:
    points = [
        point
        for path in args.plan_rankings
        for point in overestimate_points(json.loads(path.read_text()), args.horizon)
    ]
    print(overestimate_table(points, args.horizon))
    print()
    for split in SPLITS:
        rho, p, runs = rank_correlation(points, split)
        correlation = f"{_figure(rho)}, p = {_figure(p)}"
        print(f"{split}: Spearman of overestimate with last return over {runs} runs: {correlation}")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    shares = commands.add_parser("shares", help="margin shares from a cross_score.py --out file")
    shares.add_argument("cross_score", type=Path)
    shares.add_argument("--target", default="oracle", help="the margin's better end (default: oracle)")
    shares.add_argument("--reference", default="none", help="the margin's other end (default: none)")
    overestimate = commands.add_parser(
        "overestimate", help="overestimate against return, plan_ranking.py files"
    )
    overestimate.add_argument("plan_rankings", type=Path, nargs="+")
    overestimate.add_argument("--horizon", type=int, default=30)
    args = parser.parse_args(argv)
    try:
        (_shares if args.command == "shares" else _overestimate)(args)
    except (AnalysisError, OSError, json.JSONDecodeError, KeyError) as error:
        raise SystemExit(f"error: {error}") from None


if __name__ == "__main__":
    main()
