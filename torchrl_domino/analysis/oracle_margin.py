"""The oracle's margin over no context, per budget: the rows of the oracle-margin ablation (issue 46).

Each cell of the ablation is a model-based budget (``paper``, and ``paper`` with one official ingredient:
``paper_optim``, ``paper_body_mass``, ``paper_long_episodes``, ...). A cell's row reads the committed run
summaries ``results/mb_<budget>/<env>/{oracle,none}/seed<k>.json``: the last evaluation's mean return
**per step** on test and train (each setting's return over its episode's length, so budgets with other
episode lengths compare), the oracle's margin over no context with Welch's p, each run's wall-clock and
the machines they ran on; beside them the planner's ceiling, the same CEM planning through the real
simulator (``benchmarks/planner_ceiling.py``'s ``results/planner_ceiling/<budget>/<env>/seed<k>.json``).
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from torchrl_domino.reporting.comparisons import welch
from torchrl_domino.reporting.run_summaries import RunSummary, find_runs

CELLS = {  # budget -> what it adds to the appendix's budget (its YAML in recipes/algo_budget/mb_<cell>.yaml)
    "paper": "the appendix's text (baseline)",
    "paper_optim": "(a) Adam 1e-3, batches of 256, per-layer weight decay",
    "paper_long_episodes": "(c) 1000-step episodes, the same 20,000 env steps",
    "paper_body_mass": "(d) mass scales body_mass only",
    "paper_ensemble": "(b) 5-member ensemble, 5 particles",
    "paper_combined": "(a) + (b) + (d)",
}

# Cells whose ceiling is another budget's: the same physics, CEM sizes and 200-step evaluation episodes.
CEILING_OF = {"paper_optim": "paper", "paper_long_episodes": "paper"}

METHODS = ("oracle", "none")
SPLITS = ("test", "train")


def return_per_step(summary: RunSummary, split: str) -> float:
    """The last evaluation's mean over ``split``'s settings of return / episode length."""
    rows = [r for r in summary.history[-1]["results"] if r["split"] == split]
    return statistics.mean(r["episode_return"] / r["episode_len"] for r in rows)


@dataclass(frozen=True)
class MarginRow:
    """One cell: per method and split, the per-step returns of its seeds; the runs' seconds, machines."""

    budget: str
    per_step: dict[tuple[str, str], tuple[float, ...]]  # (method, split) -> one value per seed
    seconds: dict[str, tuple[float, ...]]  # method -> one value per seed
    machines: tuple[str, ...]
    ceiling: dict[str, float] | None = None  # split -> the ceiling's mean return per step

    def seeds(self, method: str) -> int:
        return len(self.seconds.get(method, ()))

    def margin(self, split: str) -> tuple[float, float]:
        """Oracle − no context in mean return per step on ``split``, and Welch's p (NaN below 2 seeds)."""
        oracle, none = (self.per_step.get((m, split), ()) for m in METHODS)
        if not oracle or not none:
            return math.nan, math.nan
        return statistics.mean(oracle) - statistics.mean(none), welch(oracle, none)


def margin_row(budget: str, runs: Sequence[RunSummary]) -> MarginRow:
    """The row of ``budget`` from the runs of one env (other methods are ignored)."""
    ours = sorted((r for r in runs if r.budget == budget and r.method in METHODS), key=lambda r: r.seed)
    per_step = {
        (method, split): tuple(return_per_step(r, split) for r in ours if r.method == method)
        for method in METHODS
        for split in SPLITS
    }
    seconds = {method: tuple(r.seconds for r in ours if r.method == method) for method in METHODS}
    return MarginRow(budget, per_step, seconds, tuple(sorted({r.machine for r in ours})))


def ceiling_per_step(results: Path, budget: str, env: str) -> dict[str, float] | None:
    """The ceiling's mean return per step per split, over the seeds committed for ``budget``."""
    paths = sorted((results / "planner_ceiling" / budget / env).glob("seed*.json"))
    if not paths:
        return None
    means = [json.loads(path.read_text())["means"] for path in paths]
    return {
        split: statistics.mean(m[split] for m in means) for split in SPLITS if all(split in m for m in means)
    }


def margin_rows(
    results: Path, budgets: Sequence[str], env: str, ceiling_of: dict[str, str] | None = None
) -> list[MarginRow]:
    """The rows of ``budgets`` on ``env`` from the committed summaries under ``results/mb_<budget>/``;
    ``ceiling_of`` names, for a budget with the physics, CEM and evaluation episodes of another, the
    budget whose ceiling it shares (default: its own)."""
    rows = []
    for budget in budgets:
        directory = results / f"mb_{budget}" / env
        runs = find_runs([directory]) if directory.is_dir() else []
        row = margin_row(budget, runs)
        ceiling = ceiling_per_step(results, (ceiling_of or {}).get(budget, budget), env)
        rows.append(MarginRow(row.budget, row.per_step, row.seconds, row.machines, ceiling))
    return rows


def _mean_std(values: Sequence[float]) -> str:
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{statistics.mean(values):.2f} ± {statistics.stdev(values):.2f}"


def _margin(row: MarginRow, split: str) -> str:
    gap, p = row.margin(split)
    if math.isnan(gap):
        return "—"
    text = f"{gap:+.2f}"
    return text if math.isnan(p) else f"{text}, p = {p:.3f}" if p >= 0.001 else f"{text}, p < 0.001"


def margin_table(rows: Sequence[MarginRow], labels: dict[str, str]) -> str:
    """The markdown table: a row per cell (``labels``: budget -> what the cell adds)."""
    lines = [
        "| cell | seeds (oracle / none) | oracle test | none test | margin test | oracle train | none train "
        "| margin train | ceiling test / train | wall-clock, min (oracle / none) | machine |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        minutes = " / ".join(
            ", ".join(f"{s / 60:.0f}" for s in row.seconds.get(m, ())) or "—" for m in METHODS
        )
        cells = [
            f"`{row.budget}`: {labels.get(row.budget, '')}",
            f"{row.seeds('oracle')} / {row.seeds('none')}",
            _mean_std(row.per_step.get(("oracle", "test"), ())),
            _mean_std(row.per_step.get(("none", "test"), ())),
            _margin(row, "test"),
            _mean_std(row.per_step.get(("oracle", "train"), ())),
            _mean_std(row.per_step.get(("none", "train"), ())),
            _margin(row, "train"),
            " / ".join(f"{row.ceiling[s]:.2f}" for s in SPLITS) if row.ceiling else "—",
            minutes,
            "; ".join(row.machines) or "—",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


BLOCK_START = "<!-- oracle-margin table: python benchmarks/oracle_margin.py --table-only -->"
BLOCK_END = "<!-- /oracle-margin table -->"


def with_table(markdown: str, table: str) -> str:
    """``markdown`` with the table between :data:`BLOCK_START` and :data:`BLOCK_END` replaced by
    ``table`` (``oracle_margin.py --update docs/results.md``); a one-line error without the block."""
    start, end = markdown.find(BLOCK_START), markdown.find(BLOCK_END)
    if start < 0 or end < start:
        raise ValueError(f"no {BLOCK_START!r} ... {BLOCK_END!r} block to update")
    return markdown[: start + len(BLOCK_START)] + "\n" + table + "\n" + markdown[end:]
