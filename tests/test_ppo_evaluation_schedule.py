"""PPO's evaluation schedule (issue 50): interim evaluations on a few settings, every ``full_eval_every``-th
and the last ``full_eval_last`` on all, the tables reading full ones, the curves the tracked settings."""

from __future__ import annotations

import statistics
from types import SimpleNamespace

import pytest

from torchrl_domino.reporting.report import Metric, curve_key
from torchrl_domino.train import build_trainer
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.ppo.evaluation_schedule import EvaluationSchedule, evaluation_frames


def test_the_schedule_walks_the_trainers_resume_points():
    # the paper's Pendulum budget: after the first update, every 10,000 frames, and the budget's end
    frames = evaluation_frames(total_frames=500_000, frames_per_batch=400, eval_every=10_000)
    assert frames[:3] == [400, 10_400, 20_400] and frames[-2:] == [490_400, 500_000] and len(frames) == 51
    # eval_every not a multiple of the batch: rounded up to whole updates
    assert evaluation_frames(total_frames=1000, frames_per_batch=300, eval_every=400) == [300, 900]


def test_every_tenth_and_the_last_five_evaluations_are_full():
    settings = {"train": list("abcdefgh"), "test": list(range(16))}
    schedule = EvaluationSchedule.build(settings, 51, 10, 5, 2, 4)
    assert [i for i in range(51) if schedule.is_full(i)] == [9, 19, 29, 39, 46, 47, 48, 49, 50]
    every = EvaluationSchedule.build(settings, 51, 1, 1, 2, 4)
    assert all(every.is_full(i) for i in range(51))  # full_eval_every=1: the paper's schedule
    # the interim settings are spread over the full set's, so a full evaluation plays them too
    assert schedule.interim(settings) == {"train": ["c", "g"], "test": [2, 6, 10, 14]}
    results = [SimpleNamespace(split="train", name=s) for s in settings["train"]] + [
        SimpleNamespace(split="test", name=s) for s in settings["test"]
    ]
    assert [r.name for r in schedule.tracked(results)] == ["c", "g", 2, 6, 10, 14]
    # None: as many as a full evaluation
    assert EvaluationSchedule.build(settings, 51, 10, 5, None, None).interim(settings) == settings


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo.full_eval_every=0", r"^algo\.full_eval_every=0 "),
        ("algo.full_eval_last=0", r"^algo\.full_eval_last=0 "),
        ("algo.interim_eval_test_settings=0", r"^algo\.interim_eval_test_settings=0 .*or null"),
    ],
)
def test_a_bad_schedule_value_is_refused_by_name(override, message, tmp_path, smoke):
    cfg = compose_config(["recipe=ppo_none", *smoke, "logger=none", override])
    with pytest.raises(ValueError, match=message):
        build_trainer(cfg, tmp_path)


def test_a_run_alternates_interim_and_full_evaluations_and_the_tables_read_the_full_ones(tmp_path, smoke):
    schedule = ["algo.interim_eval_test_settings=1", "algo.full_eval_every=2", "algo.full_eval_last=1"]
    budget = ["algo.total_frames=200", "algo.eval_every=40", "algo.eval_test_settings=3"]
    cfg = compose_config(["recipe=ppo_none", *smoke, "logger=none", *budget, *schedule])
    trainer = build_trainer(cfg, tmp_path)
    trainer.train()
    history = trainer.counters.history
    assert [entry["frames"] for entry in history] == [40, 80, 120, 160, 200]
    assert [entry["scalars"]["eval/full"] for entry in history] == [0.0, 1.0, 0.0, 1.0, 1.0]
    assert [len(entry["results"]) for entry in history] == [2, 4, 2, 4, 4]  # 1 + 1 interim, 1 + 3 full
    middle = trainer.evaluated_settings["test"][1]  # the one test setting spread over three
    assert trainer.interim_settings == {"train": trainer.evaluated_settings["train"], "test": [middle]}
    for entry in history:
        results = entry["results"]  # train then test, as the settings; a full one's second test is tracked
        tracked = results if len(results) == 2 else [results[0], results[2]]
        for split in ("train", "test"):
            expected = statistics.mean(r["episode_return"] for r in tracked if r["split"] == split)
            assert entry["scalars"][f"eval/{split}/tracked_return"] == pytest.approx(expected)
    # the tables: the last full evaluations only; the curves: the tracked settings at every evaluation
    full = [entry for entry in history if entry["scalars"]["eval/full"]]
    two_last = Metric("test", "return", "test, last 2 evals", last=2).value(history)
    assert two_last == pytest.approx(statistics.mean(e["scalars"]["eval/test/return"] for e in full[-2:]))
    assert curve_key("test", history) == "eval/test/tracked_return"
    assert curve_key("test", [{"scalars": {"eval/test/return": 1.0}}]) == "eval/test/return"
