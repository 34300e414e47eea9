"""analysis.cross_run and the executed-plan overestimate: the figures docs/results.md derives across
runs, on rows small enough to check by hand."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from torchrl_domino.analysis.cross_run import OverestimatePoint, margin_shares, rank_correlation
from torchrl_domino.analysis.loading import AnalysisError
from torchrl_domino.analysis.plan_ranking import StateRanking, executed_overestimate, rankings_from_record
from torchrl_domino.reporting.run_summaries import RunSummary


def _summary(method: str, seed: int) -> RunSummary:
    return RunSummary(Path("."), "mb", "paper", "halfcheetah_m_d", method, (), seed, 1.0, ({"scalars": {}},))


def _rows(errors: dict[str, list[float]], episodes_of: str = "random") -> tuple[list[dict], dict]:
    rows, summaries = [], {}
    for method, values in errors.items():
        for seed, value in enumerate(values):
            name = f"{method}{seed}"
            summaries[name] = _summary(method, seed)
            rows.append(
                {"episodes_of": episodes_of, "model_of": name, "split": "test", "one_step_mse": value}
            )
    return rows, summaries


def test_margin_shares_against_the_mean_and_each_reference_seed():
    """The share is (reference − method) / (reference − target) over the means: no context's 3 and 5
    (mean 4) and the oracle's 1 give a margin of 3, so 2.5 recovers half; against the seeds alone,
    0.5 / 2 and 2.5 / 4."""
    rows, summaries = _rows({"oracle": [1.0, 1.0], "none": [3.0, 5.0], "domino": [2.5]})
    shares = margin_shares(rows, summaries, "test", "one_step_mse")
    assert [s.method for s in shares] == ["oracle", "none", "domino"]
    oracle, none, domino = shares
    assert oracle.share == 1.0 and none.share == 0.0
    assert domino.share == pytest.approx(0.5)
    assert domino.share_per_reference_seed == pytest.approx((0.25, 0.625))
    assert math.isnan(domino.p_against_reference)  # one seed: no test
    # Welch: 1 ± 0 against 4 ± 1.41 is t = 3 on 1 degree of freedom
    assert oracle.p_against_reference == pytest.approx(0.2048, abs=1e-4)


def test_margin_shares_need_one_set_of_episodes_and_both_ends():
    rows, summaries = _rows({"oracle": [1.0], "none": [3.0]})
    other, _ = _rows({"none": [2.0]}, episodes_of="budget=paper,seed=0")
    with pytest.raises(AnalysisError, match="episodes of several runs"):
        margin_shares(rows + other, summaries, "test", "one_step_mse")
    with pytest.raises(AnalysisError, match="no 'tmcl' model"):
        margin_shares(rows, summaries, "test", "one_step_mse", target="tmcl")
    with pytest.raises(AnalysisError, match="unknown metric 'return'"):
        margin_shares(rows, summaries, "test", "return")


def _ranking(split: str, predicted_executed: float, real_executed: float) -> StateRanking:
    # Two horizons, candidates cem and executed; the executed column at the longest horizon is the one read.
    return StateRanking(
        split=split,
        setting={"mass": 1.0},
        step=3,
        horizons=(5, 30),
        kinds=("cem", "executed"),
        predicted=np.array([[0.0, 1.0], [9.0, predicted_executed]]),
        real=np.array([[0.0, 0.5], [9.0, real_executed]]),
        restore_error=0.0,
    )


def test_executed_overestimate_is_the_executed_plans_predicted_less_real_return():
    rows = [_ranking("train", 10.0, 4.0), _ranking("train", 6.0, 4.0), _ranking("test", 1.0, 2.0)]
    train, test = executed_overestimate(rows, 30)
    assert (train.split, train.states, train.predicted, train.real) == ("train", 2, 8.0, 4.0)
    assert train.overestimate == pytest.approx(4.0)
    assert train.standard_error == pytest.approx(np.std([6.0, 2.0], ddof=1) / np.sqrt(2))
    assert test.overestimate == pytest.approx(-1.0) and math.isnan(test.standard_error)
    assert executed_overestimate(rows, 5)[0].overestimate == pytest.approx(0.5)
    with pytest.raises(AnalysisError, match="horizon 10 was not ranked"):
        executed_overestimate(rows, 10)


def test_rankings_survive_the_scripts_json():
    """What plan_ranking.py --out writes reads back into the same rows."""
    rows = [
        _ranking("train", 10.0, 4.0),
        _ranking("train", 6.0, 4.0),
        _ranking("test", 1.0, 2.0),
        _ranking("test", 3.0, 1.0),
    ]
    saved = json.loads(
        json.dumps([{**asdict(r), "predicted": r.predicted.tolist(), "real": r.real.tolist()} for r in rows])
    )
    restored = rankings_from_record(saved)
    assert executed_overestimate(restored, 30) == executed_overestimate(rows, 30)
    assert restored[0].kinds == ("cem", "executed") and restored[0].horizons == (5, 30)


def test_rank_correlation_over_runs():
    points = [
        OverestimatePoint("m", s, "test", over, 1.0, ret)
        for s, (over, ret) in enumerate([(1, 9), (2, 5), (3, 1)])
    ]
    rho, p, runs = rank_correlation(points, "test")
    assert rho == pytest.approx(-1.0) and runs == 3 and p < 1e-6
    assert all(math.isnan(v) for v in rank_correlation(points[:2], "test")[:2])
