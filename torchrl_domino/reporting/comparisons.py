"""The paper's claims as comparisons of run summaries: each run's figure seed by seed, and the
difference of two methods' means over seeds with Welch's t-test, per column of the report's tables.

The paper ranks methods by their means over 5 seeds (Tables 1-2, Figure 3); with 3 to 5 seeds of PPO,
whose returns move by ±100 between evaluations, a ranking of means says little unless the gap is
measured against the seed spread. Welch's test (unequal variances, Welch-Satterthwaite degrees of
freedom) is that measure: ``p`` is the two-sided probability of a gap at least this large between two
methods that are alike. These tables give the figures that ``docs/results.md`` states its verdicts on
("holds", "does not hold", "within noise"), regenerated from the committed summaries:

    python -m torchrl_domino.reporting.report results/ppo_paper --per-seed --comparisons --no-figures

A document block ``<!-- report --comparisons: <dir> ... -->`` (or ``--per-seed``) holds one of them.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

from scipy import stats

from torchrl_domino.reporting.markdown_tables import captioned_table, mean_std
from torchrl_domino.reporting.run_summaries import RunSummary

__all__ = ["CLAIMED_PAIRS", "format_comparisons", "format_per_seed", "welch"]

# (method, against): the comparisons the paper's claims rest on, in this order. DOMINO over MINO is the
# decomposition's value; over T-MCL the model-based claim (about 1.5x on HalfCheetah-m-d); T-MCL and
# PEARL complete Table 1's ranking; against no context and the oracle's own margin, whether a context
# helps at all.
CLAIMED_PAIRS = (
    ("domino", "mino"),
    ("domino", "tmcl"),
    ("domino", "pearl"),
    ("domino", "none"),
    ("oracle", "none"),
)
# Below this p, a gap is named beyond noise (bold in the table).
SIGNIFICANCE = 0.05


def welch(first: Sequence[float], second: Sequence[float]) -> float:
    """Welch's two-sided p-value for ``mean(first) == mean(second)``; NaN with fewer than 2 values on a
    side or no spread on either (no test is possible)."""
    if len(first) < 2 or len(second) < 2 or statistics.stdev(first) + statistics.stdev(second) == 0:
        return math.nan
    return float(stats.ttest_ind(first, second, equal_var=False).pvalue)


def _p_value(p: float) -> str:
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"


def _comparison_cell(first: Sequence[float], second: Sequence[float], error: bool) -> str:
    """``+117 (1.45×), p = 0.041``: the gap of the means (a return's in whole numbers, an ``error``'s
    to 3 digits), for returns their ratio where both are positive, and Welch's p; bold where the gap is
    beyond noise."""
    mean_first, mean_second = statistics.mean(first), statistics.mean(second)
    text = f"{mean_first - mean_second:+.3g}" if error else f"{mean_first - mean_second:+.0f}"
    if not error and mean_first > 0 and mean_second > 0:
        text += f" ({mean_first / mean_second:.2f}×)"
    p = welch(first, second)
    if math.isnan(p):
        return f"{text}, p —"
    text = f"{text}, {_p_value(p)}"
    return f"**{text}**" if p < SIGNIFICANCE else text


def _rows_by_variant(
    rows: dict[tuple, list[RunSummary]],
) -> dict[tuple[str, tuple[str, ...], str], tuple[str, list[RunSummary]]]:
    """``{(env, variant, method): (label, runs)}``: a pair is only compared within one variant, the
    same overrides on both sides (``env.num_envs=8`` against ``env.num_envs=8``)."""
    return {(env, runs[0].variant, runs[0].method): (label, runs) for (env, label), runs in rows.items()}


def format_comparisons(metrics: Sequence, rows: dict[tuple, list[RunSummary]]) -> str:
    """A markdown table, a row per env, variant and :data:`CLAIMED_PAIRS` pair that both have rows of
    (the same variant overrides on both sides): per column of ``metrics`` (the report's
    :class:`~torchrl_domino.reporting.report.Metric` s), the first method's mean over seeds minus the
    second's, the ratio of the means for returns (the paper's "1.5×"), and Welch's p. Empty when no pair
    has both rows."""
    by_variant = _rows_by_variant(rows)
    lines = []
    for env, variant in dict.fromkeys((env, variant) for env, variant, _ in by_variant):
        for method, against in CLAIMED_PAIRS:
            if (env, variant, method) not in by_variant or (env, variant, against) not in by_variant:
                continue
            (label, first), (other, second) = (
                by_variant[(env, variant, method)],
                by_variant[(env, variant, against)],
            )
            cells = [
                _comparison_cell(
                    [metric.value(run.history) for run in first],
                    [metric.value(run.history) for run in second],
                    error=metric.lower_is_better,
                )
                for metric in metrics
            ]
            lines.append(
                f"| {env} | {label} − {other} | {len(first)} / {len(second)} | {' | '.join(cells)} |"
            )
    return captioned_table(
        "Each method's mean over seeds minus the other's (the ratio of the two where both returns are "
        "positive), and Welch's two-sided p; **bold** where p < 0.05, uncorrected for the number of "
        "comparisons (among 20 gaps between alike methods, one such p is expected by chance). In the MSE "
        "columns a negative gap is the first method's advantage.",
        "comparison",
        metrics,
        lines,
    )


def _figure(metric, value: float) -> str:
    """A return in whole numbers, an error (lower is better) to 4 digits."""
    return f"{value:.4g}" if metric.lower_is_better else f"{value:.0f}"


def format_per_seed(metrics: Sequence, rows: dict[tuple, list[RunSummary]]) -> str:
    """A markdown table of each run's figure, a row per (env, method), a column per seed: the first two
    of ``metrics`` joined ``a / b`` (PPO: the last evaluation's train / test return), then their means
    ± std over seeds, as the report's table gives them."""
    shown = metrics[:2]
    seeds = sorted({run.seed for runs in rows.values() for run in runs})
    lines = [
        f"Each seed's {' / '.join(m.header for m in shown)} at the last evaluation"
        + (", then the mean ± std over seeds." if len(seeds) > 1 else "."),
        "",
        f"| env | method | {' | '.join(f'seed {seed}' for seed in seeds)} | mean ± std |",
        "|---|---|" + "---|" * (len(seeds) + 1),
    ]
    for (env, label), runs in rows.items():
        by_seed = {run.seed: run for run in runs}
        cells = [
            " / ".join(_figure(m, m.value(by_seed[seed].history)) for m in shown) if seed in by_seed else ""
            for seed in seeds
        ]
        spread = " / ".join(mean_std([m.value(run.history) for run in runs]) for m in shown)
        lines.append(f"| {env} | {label} | {' | '.join(cells)} | {spread} |")
    return "\n".join(lines)
