"""The report's markdown: a figure over seeds as ``mean ± std``, and a captioned table with a column per
metric (``python -m torchrl_domino.reporting.report`` and :mod:`torchrl_domino.reporting.comparisons`)."""

from __future__ import annotations

import statistics
from collections.abc import Sequence

__all__ = ["captioned_table", "mean_std"]


def mean_std(values: Sequence[float]) -> str:
    """``mean ± std`` over seeds; returns (|mean| ≥ 100) in whole numbers, small errors to 4 digits."""
    mean = statistics.mean(values)
    whole = abs(mean) >= 100
    text = f"{mean:.0f}" if whole else f"{mean:.4g}"
    if len(values) == 1:
        return text
    std = statistics.stdev(values)
    return f"{text} ± {std:.0f}" if whole else f"{text} ± {std:.2g}"


def captioned_table(caption: str, row_header: str, metrics: Sequence, lines: Sequence[str]) -> str:
    """``caption``, then a table ``| env | <row_header> | seeds | <a column per metric> |`` of ``lines``
    (each a markdown row); empty when there is no line."""
    if not lines:
        return ""
    header = [
        caption,
        "",
        f"| env | {row_header} | seeds | {' | '.join(m.header for m in metrics)} |",
        "|---|---|---|" + "---|" * len(metrics),
    ]
    return "\n".join([*header, *lines])
