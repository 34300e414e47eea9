"""Scalars and the final table of an evaluation: per setting, and averaged per split."""

from __future__ import annotations

import math
from collections.abc import Sequence

from torchrl_domino.training.evaluation import SettingResult

METRICS = ("episode_return", "one_step_mse", "multi_step_mse")
_COLUMN = {"episode_return": "return", "one_step_mse": "1-step MSE", "multi_step_mse": "k-step MSE"}
_SHORT = {"episode_return": "return", "one_step_mse": "one_step_mse", "multi_step_mse": "multi_step_mse"}


def _scored(results: Sequence[SettingResult]) -> tuple[str, ...]:
    """The metrics the results have (model-free runs have no prediction errors: NaN)."""
    return tuple(m for m in METRICS if not all(math.isnan(getattr(r, m)) for r in results))


def split_means(results: Sequence[SettingResult]) -> dict[str, dict[str, float]]:
    """``{split: {metric: mean over the split's settings}}``."""
    means: dict[str, dict[str, float]] = {}
    for split in dict.fromkeys(r.split for r in results):
        rows = [r for r in results if r.split == split]
        means[split] = {m: sum(getattr(r, m) for r in rows) / len(rows) for m in _scored(results)}
    return means


def summarize(results: Sequence[SettingResult]) -> dict[str, float]:
    """Scalars to log: ``eval/<split>/<metric>`` (split means) and
    ``eval/<split>/setting_<id>/<metric>`` (each setting)."""
    scalars = {
        f"eval/{split}/{_SHORT[m]}": value
        for split, metrics in split_means(results).items()
        for m, value in metrics.items()
    }
    for r in results:
        for m in _scored(results):
            scalars[f"eval/{r.split}/setting_{r.setting_id}/{_SHORT[m]}"] = getattr(r, m)
    return scalars


def _format(metric: str, value: float) -> str:
    return f"{value:.1f}" if metric == "episode_return" else f"{value:.4g}"


def format_table(results: Sequence[SettingResult], title: str = "") -> str:
    """The per-setting table printed at the end of a run, with a mean row per split."""
    if not results:
        return f"{title}\n(no evaluation)"
    names = list(results[0].confounders)
    metrics = _scored(results)
    header = ["split", "setting", *names, *(_COLUMN[m] for m in metrics)]
    rows = [
        [r.split, str(r.setting_id), *(f"{r.confounders[n]:g}" for n in names)]
        + [_format(m, getattr(r, m)) for m in metrics]
        for r in results
    ]
    summary = [
        [split, "mean", *([""] * len(names)), *(_format(m, means[m]) for m in metrics)]
        for split, means in split_means(results).items()
    ]
    widths = [max(len(row[i]) for row in [header, *rows, *summary]) for i in range(len(header))]

    def line(row: list[str]) -> str:
        return "  ".join(cell.rjust(width) for cell, width in zip(row, widths, strict=True))

    rule = "-" * len(line(header))
    parts = [title, line(header), rule, *map(line, rows), rule, *map(line, summary)]
    return "\n".join(p for p in parts if p)
