"""Figures across the runs of one env, from the saved output of ``benchmarks/cross_score.py`` and
``benchmarks/plan_ranking.py`` (``--out``), so that what docs/results.md derives from their rows is a
command too (``benchmarks/cross_run.py``).

* :func:`margin_shares`: on common episodes, each method's error as a share of the oracle's margin
  over no context (issue 28's "how much of the oracle's margin a method recovers, in prediction"):
  ``(reference - method) / (reference - target)`` with the means over seeds; 1 is the oracle's error,
  0 no context's, below 0 worse than no context. Beside it the same share against each reference
  seed alone, which shows how much the reference's own spread moves it, and Welch's p against the
  reference.
* :func:`overestimate_points` and :func:`rank_correlation`: does a run's overestimate of its executed
  plans (:func:`~torchrl_domino.analysis.plan_ranking.executed_overestimate`) rank its return? One
  point per run: the overestimate on a split against the last evaluation's return there, read from
  the run's own summary (``<run_dir>/results.json``).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from scipy.stats import spearmanr

from torchrl_domino.analysis.loading import AnalysisError, run_names
from torchrl_domino.analysis.plan_ranking import executed_overestimate, rankings_from_record
from torchrl_domino.reporting.comparisons import welch
from torchrl_domino.reporting.run_summaries import RunSummary, read_summary

__all__ = [
    "ERROR_METRICS",
    "MarginShare",
    "OverestimatePoint",
    "margin_shares",
    "overestimate_points",
    "rank_correlation",
    "run_summaries",
]

# cross_score.py's error columns, by the name its rows give them.
ERROR_METRICS = ("one_step_mse", "multi_step_mse")


@dataclass(frozen=True)
class MarginShare:
    """One method's error on one split: its seeds' values, their mean and the share of the margin."""

    method: str
    values: tuple[float, ...]
    share: float
    share_per_reference_seed: tuple[float, ...]
    p_against_reference: float

    @property
    def mean(self) -> float:
        return statistics.mean(self.values)

    @property
    def std(self) -> float:
        return statistics.stdev(self.values) if len(self.values) > 1 else math.nan


@dataclass(frozen=True)
class OverestimatePoint:
    """One run on one split: how much its model overrates its executed plans, and its return."""

    method: str
    seed: int
    split: str
    overestimate: float
    standard_error: float
    last_return: float


def run_summaries(run_dirs: Sequence[str | Path]) -> dict[str, RunSummary]:
    """Each run's summary by the name the analysis scripts give it (:func:`run_names`)."""
    summaries = {}
    for name, run_dir in zip(run_names(run_dirs), run_dirs, strict=True):
        summary = read_summary(Path(run_dir) / "results.json")
        if summary is None:
            raise AnalysisError(f"{run_dir}/results.json is not a run summary; give the runs' directories")
        summaries[name] = summary
    return summaries


def margin_shares(
    rows: Sequence[Mapping],
    summaries: Mapping[str, RunSummary],
    split: str,
    metric: str,
    target: str = "oracle",
    reference: str = "none",
) -> list[MarginShare]:
    """A :class:`MarginShare` per method (the target and the reference first) of ``metric`` on
    ``split``, from cross-score rows of one set of episodes (one ``episodes_of``).

    ``rows``: :class:`cross_score.CrossScore` records as dicts; ``summaries`` names each ``model_of``'s
    run, whose method the rows are grouped by."""
    if metric not in ERROR_METRICS:
        raise AnalysisError(f"unknown metric {metric!r}; choose from {', '.join(ERROR_METRICS)}")
    if len({r["episodes_of"] for r in rows}) != 1:
        raise AnalysisError("the rows score episodes of several runs; shares need one set of episodes")
    by_method: dict[str, list[float]] = {}
    for row in rows:
        if row["split"] == split:
            by_method.setdefault(summaries[row["model_of"]].method, []).append(float(row[metric]))
    for needed in (target, reference):
        if needed not in by_method:
            raise AnalysisError(
                f"no {needed!r} model among the rows' methods ({', '.join(sorted(by_method))})"
            )
    reference_values, target_mean = by_method[reference], statistics.mean(by_method[target])
    order = [target, reference, *sorted(m for m in by_method if m not in (target, reference))]
    shares = []
    for method in order:
        values = by_method[method]
        mean = statistics.mean(values)
        shares.append(
            MarginShare(
                method=method,
                values=tuple(values),
                share=_share(statistics.mean(reference_values), mean, target_mean),
                share_per_reference_seed=tuple(_share(r, mean, target_mean) for r in reference_values),
                p_against_reference=welch(values, reference_values),
            )
        )
    return shares


def _share(reference: float, method: float, target: float) -> float:
    margin = reference - target
    return (reference - method) / margin if margin != 0 else math.nan


def overestimate_points(record: Mapping, horizon: int = 30) -> list[OverestimatePoint]:
    """One :class:`OverestimatePoint` per run and split of a ``plan_ranking.py --out`` record."""
    run_dirs = record["args"]["run_dirs"]
    summaries = run_summaries(run_dirs)
    points = []
    for name, states in record["states"].items():
        summary = summaries[name]
        scalars = summary.history[-1]["scalars"]
        for estimate in executed_overestimate(rankings_from_record(states), horizon):
            points.append(
                OverestimatePoint(
                    method=summary.method,
                    seed=summary.seed,
                    split=estimate.split,
                    overestimate=estimate.overestimate,
                    standard_error=estimate.standard_error,
                    last_return=float(scalars[f"eval/{estimate.split}/return"]),
                )
            )
    return points


def rank_correlation(points: Sequence[OverestimatePoint], split: str) -> tuple[float, float, int]:
    """Spearman's correlation of overestimate with last return over the runs on ``split``: ``(rho, p,
    runs)``; NaN with fewer than 3 runs."""
    chosen = [p for p in points if p.split == split]
    if len(chosen) < 3:
        return math.nan, math.nan, len(chosen)
    result = spearmanr([p.overestimate for p in chosen], [p.last_return for p in chosen])
    return float(result.statistic), float(result.pvalue), len(chosen)
