"""``python -m torchrl_domino.reporting.report <dir> [...]``: the mean ± std tables and learning curves of
many runs.

It reads every run summary under the directories it is given: the ``results.json`` of each run of a
multirun (``multirun/<overrides>/results.json``), or the committed copies under ``results/``
(``results/<sweep>/<env>/<method>/seed<k>.json``). A summary says which recipe, env, budget and seed it
ran (its ``choices`` and ``overrides``), so where a file lies does not matter. Runs that differ only in
their seed make one row; any other override (``encoder=mlp``, ``loss.cross_estimator=paper``) makes a
row of its own, named in brackets. A model-free table at ``budget=paper`` ends with the paper's own
train / test figure for each row (Tables 1-2, :mod:`torchrl_domino.reporting.paper_figures`).

    python -m torchrl_domino.reporting.report multirun                  # a sweep's tables, and its curves
    python -m torchrl_domino.reporting.report results/mb_medium --no-figures
    python -m torchrl_domino.reporting.report --update docs/results.md  # regenerate the tables in the docs
    python -m torchrl_domino.reporting.report --check docs/results.md   # exit 1 if a table there is stale

In a markdown file, a table the report owns sits between ``<!-- report: <dir> [<dir> ...] -->`` and
``<!-- /report -->``; ``--update`` rewrites each such block from its directories (relative to the
current directory), ``--check`` only compares. PEARL's runs join PPO's table, at another budget if PPO ran
at one only, with their budget in the row's name.
"""

from __future__ import annotations

import argparse
import math
import re
import statistics
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from torchrl_domino.reporting.comparisons import SIGNIFICANCE, format_comparisons, format_per_seed, welch
from torchrl_domino.reporting.markdown_tables import captioned_table, mean_std
from torchrl_domino.reporting.paper_figures import model_free_figure
from torchrl_domino.reporting.run_summaries import (
    ENV_ORDER,
    LABELS,
    NO_ADAPT,
    RunSummary,
    find_runs,
    read_summary,
)

__all__ = ["find_runs", "main", "mean_std", "plot_curves", "read_summary", "report", "update_document"]

REPORT_BLOCK = re.compile(
    r"(<!-- report(?P<views>(?: --[a-z-]+)*): (?P<dir>\S+(?: \S+)*) -->\n)(?P<body>.*?)(<!-- /report -->)",
    re.DOTALL,
)
# What a block or the command line shows: the mean ± std tables (a block's default, always on the
# command line), and the comparisons module's views (--per-seed, --comparisons).
VIEWS = ("tables", "per-seed", "comparisons")


@dataclass(frozen=True)
class Metric:
    """One column: ``eval/<split>/<name>``, averaged over a run's last ``last`` full evaluations.

    ``last > 1`` smooths a single evaluation episode per setting: PPO's returns move by ±100 between
    evaluations 10k steps apart. A PPO run's interim evaluations (``eval/full`` 0: a few settings, see
    :mod:`~torchrl_domino.training.ppo.evaluation_schedule`) are left out; a history without the flag
    is all full.
    """

    split: str
    name: str
    header: str
    last: int = 1
    lower_is_better: bool = False

    def value(self, history: Sequence[dict]) -> float:
        full = [entry for entry in history if entry["scalars"].get("eval/full", 1.0)]
        return statistics.mean(
            entry["scalars"][f"eval/{self.split}/{self.name}"] for entry in full[-self.last :]
        )


METRICS = {
    "mb": (
        Metric("test", "return", "test return"),
        Metric("test", "one_step_mse", "test 1-step MSE", lower_is_better=True),
        Metric("test", "multi_step_mse", "test 5-step MSE", lower_is_better=True),
        Metric("train", "return", "train return"),
    ),
    "ppo": (
        Metric("train", "return", "train return"),
        Metric("test", "return", "test return"),
        Metric("train", "return", "train, last 5 evals", last=5),
        Metric("test", "return", "test, last 5 evals", last=5),
    ),
}


def _order(run: RunSummary) -> tuple:
    env = ENV_ORDER.index(run.env) if run.env in ENV_ORDER else len(ENV_ORDER)
    base = run.method.removesuffix(NO_ADAPT)  # a method's variant w/o adaptive planning right after it
    method = list(LABELS).index(base) if base in LABELS else len(LABELS)
    return (env, run.env, method, base, run.method, run.variant, run.seed)


# Algos whose rows join another algo's table: PEARL is a model-free row beside PPO+DOMINO (Tables 1-2).
TABLE_OF = {"pearl": "ppo"}


def grouped(runs: Iterable[RunSummary]) -> dict[tuple[str, str], dict[tuple, list[RunSummary]]]:
    """``{(algo, budget): {(env, label): [runs over seeds]}}``, in the tables' order.

    A guest algo's runs (``TABLE_OF``: PEARL) at a budget where their host (PPO) has no runs join the
    host's table when the host ran at one budget only, labelled with their own budget
    (``PEARL [budget=medium]`` beside PPO at ``paper``): Table 1 with every row, each budget said.
    """
    runs = sorted(runs, key=_order)  # the joined rows keep the env and method order
    host_budgets: dict[str, set[str]] = defaultdict(set)
    for run in runs:
        if run.algo not in TABLE_OF:
            host_budgets[run.algo].add(run.budget)
    tables: dict = defaultdict(dict)
    for run in runs:
        algo, budget, label = TABLE_OF.get(run.algo, run.algo), run.budget, run.label
        budgets = host_budgets.get(algo, set())
        if algo != run.algo and budget not in budgets and len(budgets) == 1:
            (budget,) = budgets
            label = f"{label} [budget={run.budget}]"
        tables[(algo, budget)].setdefault((run.env, label), []).append(run)
    return dict(sorted(tables.items()))


def _machines(runs: Iterable[RunSummary]) -> list[str]:
    return sorted({run.machine for run in runs})


def _paper_figure(runs: Sequence[RunSummary]) -> str:
    run = runs[0]
    return "—" if run.variant else model_free_figure(run.env, run.method)


def format_table(algo: str, rows: dict[tuple, list[RunSummary]], budget: str | None = None) -> str:
    """A markdown table: mean ± std over the seeds of each (env, method) of one algo and budget.

    A model-free table at ``budget="paper"`` gets the paper's own train / test figure of each row
    (Tables 1-2, :mod:`torchrl_domino.reporting.paper_figures`) as its last column.

    A table whose runs come from more than one machine (:attr:`RunSummary.machine`; a summary older than
    the machine record counts as ``unrecorded``) gets a ``machine`` column, and a row whose seeds ran
    on different machines marks its ``s/run`` mean with ``†`` and a footnote says what it averages.
    """
    metrics = METRICS[algo]
    mixed = len(_machines(run for runs in rows.values() for run in runs)) > 1
    beside_paper = algo == "ppo" and budget == "paper"
    machine_header = " machine |" if mixed else ""
    paper_header = " paper's train / test (Tables 1-2) |" if beside_paper else ""
    lines = [
        f"| env | method | seeds | {' | '.join(m.header for m in metrics)} | s/run |{machine_header}"
        + paper_header,
        "|---|---|---|" + "---|" * (len(metrics) + 1 + mixed + beside_paper),
    ]
    averaged_across = False
    for (env, label), runs in rows.items():
        cells = [mean_std([metric.value(run.history) for run in runs]) for metric in metrics]
        seconds = f"{statistics.mean(run.seconds for run in runs):.0f}"
        machine_cell = ""
        if mixed:
            machines = _machines(runs)
            if len(machines) > 1:
                seconds, averaged_across = f"{seconds} †", True
            machine_cell = f" {'; '.join(machines)} |"
        paper_cell = f" {_paper_figure(runs)} |" if beside_paper else ""
        lines.append(
            f"| {env} | {label} | {len(runs)} | {' | '.join(cells)} | {seconds} |{machine_cell}{paper_cell}"
        )
    if mixed:
        lines.append("")
        lines.append(
            "Runs from more than one machine: compare s/run only within one machine"
            + ("; † averages runs from different machines." if averaged_across else ".")
        )
    shares = format_margin_shares(algo, rows)
    return "\n".join(lines) + (f"\n\n{shares}" if shares else "")


def _reference_rows(
    rows: dict[tuple, list[RunSummary]], env: str, variant: tuple[str, ...]
) -> dict[str, list[RunSummary]]:
    """The oracle's and no context's rows of ``env``, by method: those run with ``variant``'s overrides
    where it has both (``env.num_envs=8`` against ``env.num_envs=8``, as the comparisons pair them),
    else those without overrides."""

    def of(overrides: tuple[str, ...]) -> dict[str, list[RunSummary]]:
        return {
            runs[0].method: runs
            for (row_env, _), runs in rows.items()
            if row_env == env and runs[0].variant == overrides and runs[0].method in ("oracle", "none")
        }

    same = of(variant)
    return same if len(same) == 2 else of(())


def _margin_is_real(metric: Metric, oracle: Sequence[RunSummary], none: Sequence[RunSummary]) -> bool:
    """Whether the oracle is ahead of no context on ``metric``, and, where both have 2 seeds or more,
    beyond noise (Welch's p < 0.05): a share of a margin inside the seed spread is noise."""
    oracle_values = [metric.value(run.history) for run in oracle]
    none_values = [metric.value(run.history) for run in none]
    gap = statistics.mean(oracle_values) - statistics.mean(none_values)
    if not (gap < 0 if metric.lower_is_better else gap > 0):
        return False
    p = welch(oracle_values, none_values)
    return math.isnan(p) or p < SIGNIFICANCE


def format_margin_shares(algo: str, rows: dict[tuple, list[RunSummary]]) -> str:
    """What share of the oracle's margin over no context each other row recovers, per column:
    ``(method − none) / (oracle − none)`` of the means over seeds (1: the oracle's, 0: no context's, below
    0: worse than no context), ``—`` where the oracle is not ahead of no context beyond noise
    (:func:`_margin_is_real`). Empty when no env has both an oracle and a no-context row."""
    metrics = METRICS[algo]

    def means(runs: Sequence[RunSummary]) -> list[float]:
        return [statistics.mean(metric.value(run.history) for run in runs) for metric in metrics]

    lines = []
    for (env, label), runs in rows.items():
        references = _reference_rows(rows, env, runs[0].variant)
        if len(references) < 2 or any(runs is reference for reference in references.values()):
            continue
        if runs[0].budget != references["oracle"][0].budget:  # a joined row of another budget
            continue
        oracle, none, method = means(references["oracle"]), means(references["none"]), means(runs)
        cells = []
        for metric, o, n, m in zip(metrics, oracle, none, method, strict=True):
            real = _margin_is_real(metric, references["oracle"], references["none"])
            cells.append(f"{(m - n) / (o - n):.2f}" if real else "—")
        lines.append(f"| {env} | {label} | {len(runs)} | {' | '.join(cells)} |")
    return captioned_table(
        "Share of the oracle's margin over no context recovered, per column: (method − none) / "
        "(oracle − none) of the means over seeds; 1 is the oracle's, 0 no context's, — where the oracle "
        "is not ahead of no context, or (with 2 seeds or more of each) not beyond noise (Welch's p ≥ 0.05).",
        "method",
        metrics,
        lines,
    )


def _view(view: str, algo: str, budget: str, rows: dict[tuple, list[RunSummary]]) -> str:
    if view == "tables":
        return format_table(algo, rows, budget)
    if view == "per-seed":
        return format_per_seed(METRICS[algo], rows)
    if view == "comparisons":
        return format_comparisons(METRICS[algo], rows) or "No claimed pair of methods has runs of both."
    raise ValueError(f"unknown report view {view!r}; choose from {', '.join(VIEWS)}")


def report(runs: Sequence[RunSummary], views: Sequence[str] = ("tables",)) -> str:
    """The ``views`` of ``runs`` (``tables``: the mean ± std tables; ``per-seed``, ``comparisons``:
    :mod:`torchrl_domino.reporting.comparisons`): one of each per (algo, budget), titled when there are
    several."""
    tables = grouped(runs)
    parts = [_view(view, algo, budget, rows) for (algo, budget), rows in tables.items() for view in views]
    if len(tables) == 1:
        return "\n\n".join(parts)
    titles = [f"**{algo}, budget `{budget}`**" for algo, budget in tables for _ in views]
    return "\n\n".join(f"{title}\n\n{part}" for title, part in zip(titles, parts, strict=True))


def update_document(text: str, render) -> str:
    """``text`` with each ``<!-- report[ --<view>...]: <dir> -->`` block's body replaced by
    ``render(dir, views)``; a block without a view holds the tables."""

    def block(match: re.Match) -> str:
        views = tuple(view.removeprefix("--") for view in match.group("views").split()) or ("tables",)
        body = render(match.group("dir"), views)
        return f"{match.group(1)}{body}\n{match.group(5)}"

    return REPORT_BLOCK.sub(block, text)


def _render(directories: str, views: Sequence[str] = ("tables",)) -> str:
    """The ``views`` of a block's directories: one, or several separated by spaces."""
    runs = find_runs([Path(directory) for directory in directories.split()])
    if not runs:
        raise FileNotFoundError(f"no run summary (results.json, seed*.json) under {directories}")
    return report(runs, views)


def curve_key(split: str, entries: Sequence[dict]) -> str:
    """The scalar a learning curve draws: the interim settings' mean return where every evaluation
    recorded it (a PPO run with interim evaluations: the same settings at every point), else the
    evaluations' mean return."""
    tracked = f"eval/{split}/tracked_return"
    return tracked if all(tracked in entry["scalars"] for entry in entries) else f"eval/{split}/return"


def plot_curves(runs: Sequence[RunSummary], out: Path, dpi: int = 100) -> list[Path]:
    """One PNG per (algo, budget): train and test return against environment steps, a row per env, a
    line per method (the mean over seeds) with the range over seeds as a band. Returns the files."""
    import matplotlib

    matplotlib.use("Agg")  # files only: no display on the machines this runs on
    import matplotlib.pyplot as plt
    import numpy as np

    written = []
    for (algo, budget), rows in grouped(runs).items():
        envs = list(dict.fromkeys(env for env, _ in rows))
        labels = sorted({label for _, label in rows})
        colours = {label: f"C{index % 10}" for index, label in enumerate(labels)}  # the same in every panel
        figure, axes = plt.subplots(len(envs), 2, figsize=(10, 3.4 * len(envs)), squeeze=False)
        for (env, label), seeds in rows.items():
            length = min(len(run.history) for run in seeds)  # a shorter (stopped) run cuts the curve
            frames = np.array([entry["scalars"]["collect/frames"] for entry in seeds[0].history[:length]])
            for column, split in enumerate(("train", "test")):
                axis = axes[envs.index(env)][column]
                key = curve_key(split, [entry for run in seeds for entry in run.history[:length]])
                values = np.array(
                    [[entry["scalars"][key] for entry in run.history[:length]] for run in seeds]
                )
                name = f"{label} ({len(seeds)} seed{'s' * (len(seeds) > 1)})"
                axis.plot(frames, values.mean(0), label=name, color=colours[label])
                if len(seeds) > 1:
                    axis.fill_between(frames, values.min(0), values.max(0), color=colours[label], alpha=0.2)
                axis.set_title(f"{env}: {split} settings" + (" (interim ones)" if "tracked" in key else ""))
                axis.set_xlabel("environment steps")
                axis.set_ylabel("return")
                axis.grid(alpha=0.3)
        for row in axes:
            row[0].legend(fontsize="small")
        figure.suptitle(f"{algo}, budget {budget}")
        figure.tight_layout()
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"curves_{algo}_{budget}.png"
        figure.savefig(path, dpi=dpi)
        plt.close(figure)
        written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("directories", nargs="*", type=Path, help="multirun directories or results/ trees")
    parser.add_argument(
        "--out", type=Path, default=Path("report"), help="where the curves go (default: report/)"
    )
    parser.add_argument("--no-figures", action="store_true", help="print the tables only")
    parser.add_argument(
        "--per-seed", action="store_true", help="also each run's train / test return, seed by seed"
    )
    parser.add_argument(
        "--comparisons",
        action="store_true",
        help="also the claimed pairs' gaps of means with Welch's p (torchrl_domino.reporting.comparisons)",
    )
    parser.add_argument(
        "--update", type=Path, metavar="MARKDOWN", help="regenerate the report blocks of a file"
    )
    parser.add_argument(
        "--check", type=Path, metavar="MARKDOWN", help="exit 1 if a report block there is stale"
    )
    args = parser.parse_args(argv)
    try:
        for document in filter(None, (args.update, args.check)):
            text = document.read_text()
            fresh = update_document(text, _render)
            if args.check is not None and fresh != text:
                stale = [m.group("dir") for m in REPORT_BLOCK.finditer(text) if m.group(0) not in fresh]
                raise SystemExit(
                    f"error: {document}: stale report tables for {', '.join(stale)}; run --update"
                )
            if args.update is not None:
                document.write_text(fresh)
                print(f"updated {len(REPORT_BLOCK.findall(fresh))} report tables in {document}")
        if not args.directories:
            if args.update is None and args.check is None:
                parser.error(
                    "give a directory of runs (a multirun directory or results/), or --update/--check"
                )
            return
        runs = find_runs(args.directories)
        if not runs:
            names = ", ".join(map(str, args.directories))
            raise SystemExit(f"error: no run summary (results.json, seed*.json) under {names}")
    except (FileNotFoundError, OSError, ValueError) as error:
        raise SystemExit(f"error: {error}") from None
    views = ["tables"] + [view for view in VIEWS[1:] if getattr(args, view.replace("-", "_"))]
    print(report(runs, views))
    if not args.no_figures:
        for path in plot_curves(runs, args.out):
            print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
