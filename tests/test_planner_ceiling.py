"""The planner's ceiling (analysis/planner_ceiling.py, analysis/simulator.py, benchmarks/planner_ceiling.py):
the CEM objective is the real env's return from the exact state, scoring leaves the episode undisturbed,
an episode is repeatable and beats random actions, and bad input is a one-line error before any work."""

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import domino_envs  # noqa: F401  (registers the envs)
from torchrl_domino.analysis import planner_ceiling
from torchrl_domino.analysis.planner_ceiling import (
    CEMSettings,
    budget_config,
    ceiling_episode,
    real_objective,
)
from torchrl_domino.analysis.simulator import MujocoState, make_scorer

CHEETAH = "domino_envs/HalfCheetah-m-d-v0"
ANT = "domino_envs/Ant-m-d-v0"
LIGHT = {"mass": 0.4, "damping": 0.4}  # a light Ant jumps out of its healthy height: some plans terminate
SMALL = CEMSettings(horizon=4, population=8, num_elites=2, iterations=2)


def _env_after(env_id, setting, prefix):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0, options={"confounders": setting})
    for action in prefix:
        env.step(action)
    return env


def _played(env_id, setting, prefix, plan):
    """The return of ``plan`` in a fresh env brought to the state by playing ``prefix`` (no restore)."""
    env = _env_after(env_id, setting, prefix)
    total, terminated = 0.0, False
    for action in plan:
        _, reward, terminated, _, _ = env.step(action)
        total += reward
        if terminated:
            break
    env.close()
    return total, terminated


@pytest.mark.parametrize("scorer", ["rollout", "step"])
@pytest.mark.parametrize(("env_id", "setting"), [(CHEETAH, {"mass": 1.15, "damping": 0.85}), (ANT, LIGHT)])
def test_the_objective_is_the_return_the_env_gives_playing_the_plan_from_that_state(env_id, setting, scorer):
    rng = np.random.default_rng(0)
    act = gym.make(env_id).action_space.shape[0]
    prefix = rng.uniform(-1, 1, (5, act)).astype(np.float32)
    plans = rng.uniform(-1, 1, (8, 20, act)).astype(np.float32)
    env = _env_after(env_id, setting, prefix)
    scoring = make_scorer(env, scorer, threads=2)
    objective = real_objective(scoring, MujocoState(env).capture())
    returns = objective(torch.from_numpy(plans)[None])
    scoring.close()
    assert returns.shape == (1, 8)
    played = [_played(env_id, setting, prefix, plan) for plan in plans]
    assert returns[0].tolist() == [total for total, _ in played]  # bit for bit
    if env_id == ANT:
        assert 0 < sum(terminated for _, terminated in played) < len(plans)  # rewards stop at a termination


@pytest.mark.parametrize("scorer", ["rollout", "step"])
def test_scoring_leaves_the_episode_as_it_was(scorer):
    rng = np.random.default_rng(1)
    prefix = rng.uniform(-1, 1, (4, 8)).astype(np.float32)
    env, untouched = _env_after(ANT, LIGHT, prefix), _env_after(ANT, LIGHT, prefix)
    simulator = MujocoState(env)
    state = simulator.capture()
    scoring = make_scorer(env, scorer)
    real_objective(scoring, state)(torch.from_numpy(rng.uniform(-1, 1, (1, 16, 10, 8)).astype(np.float32)))
    scoring.close()
    assert np.array_equal(simulator.capture(), state)
    for action in rng.uniform(-1, 1, (3, 8)).astype(np.float32):  # the episode goes on as if never scored
        moved, alone = env.step(action), untouched.step(action)
        assert np.array_equal(moved[0], alone[0]) and moved[1:3] == alone[1:3]


def test_a_short_episode_is_repeatable_and_the_same_through_either_scorer():
    setting = {"mass": 0.85, "damping": 1.25}
    first = ceiling_episode(CHEETAH, setting, 3, SMALL, seed=4, progress=False)
    again = ceiling_episode(CHEETAH, setting, 3, SMALL, seed=4, progress=False)
    stepped = ceiling_episode(CHEETAH, setting, 3, SMALL, seed=4, scorer="step", progress=False)
    other = ceiling_episode(CHEETAH, setting, 3, SMALL, seed=5, progress=False)
    assert first.episode_return == again.episode_return == stepped.episode_return
    assert other.episode_return != first.episode_return
    assert (first.steps, first.terminated, first.return_per_step) == (3, False, first.episode_return / 3)


def test_planning_through_the_simulator_beats_random_actions_on_halfcheetah():
    setting = {"mass": 1.0, "damping": 1.0}
    cem = CEMSettings(horizon=5, population=32, num_elites=8, iterations=2)
    for seed in (0, 1):  # measured: planned 6.4 and 8.2 over 10 steps, random -4.4 and -1.6
        env = gym.make(CHEETAH).unwrapped
        env.reset(seed=seed, options={"confounders": setting})
        rng = np.random.default_rng(seed)
        random_return = sum(env.step(rng.uniform(-1, 1, 6).astype(np.float32))[1] for _ in range(10))
        planned = ceiling_episode(CHEETAH, setting, 10, cem, seed, progress=False).episode_return
        assert planned > random_return + 3


def test_the_library_defaults_are_budget_paper_s_planner():
    planner = budget_config("paper", "halfcheetah_m_d").planner
    assert CEMSettings() == CEMSettings(**{f.name: planner[f.name] for f in dataclasses.fields(CEMSettings)})


def test_the_script_writes_a_row_per_setting_with_what_made_it(tmp_path, capsys, run_benchmark):
    out = tmp_path / "ceiling.json"
    small = ["--horizon", "3", "--population", "6", "--num-elites", "2", "--iterations", "1"]
    argv = ["--env", "ant_m_d", "--episode-len", "2", "--settings", "interim", "--test-settings", "1",
            "--out", str(out), "--no-progress", *small]  # fmt: skip
    run_benchmark("planner_ceiling", argv)
    record = json.loads(out.read_text())
    assert [(r["split"], r["steps"]) for r in record["rows"]] == [("train", 2), ("train", 2), ("test", 2)]
    assert record["env_id"] == ANT and record["scorer"] == "rollout" and "commit" in record
    assert record["cem"] == {"horizon": 3, "population": 6, "num_elites": 2, "iterations": 1, "momentum": 0.1,
                             "init_var": 0.25}  # fmt: skip
    row = {"setting_id", "confounders", "episode_return", "return_per_step", "seconds", "terminated"}
    assert set(record["rows"][0]) >= row
    assert record["machine"]["cpu_model"] and record["budget"] == "paper" and record["gym_kwargs"] == {}
    printed = capsys.readouterr().out
    assert printed.startswith("machine: ") and "train mean return / step" in printed.splitlines()[-4]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--env", "cheetah"], "--env='cheetah' is neither a recipe env name (ant_m_d"),
        (["--env", "pendulum_m_l"], "domino_envs/Pendulum-m-l-v0 is not a MuJoCo env"),
        (["--train-settings", "0"], "--train-settings=0 must be a positive int or all"),
        (
            ["--test-settings", "17"],
            "--test-settings=17 is more than domino_envs/HalfCheetah-m-d-v0's 16 test",
        ),
        (["--population", "0"], "--population=0 must be a positive int"),
        (["--episode-len", "-1"], "--episode-len=-1 must be a positive int"),
        (["--num-elites", "300"], "--num-elites=300 must be <= --population=200"),
        (["--env", "pendulum_m_l", "--scorer", "rollout"], "is not a MuJoCo env"),
        (["--budget", "huge"], "--budget=huge is not a model-based budget; choose one of cpu, medium,"),
    ],
)
def test_bad_input_is_a_one_line_error_before_any_work(argv, message, monkeypatch, run_benchmark):
    def no_work(*args, **kwargs):
        raise AssertionError("an episode ran")

    monkeypatch.setattr(planner_ceiling, "ceiling_episode", no_work)  # what the script imports
    with pytest.raises(SystemExit) as refused:
        run_benchmark("planner_ceiling", argv)
    text = str(refused.value)
    assert text.startswith("error: ") and message in text and "\n" not in text


def test_a_budgets_physics_reaches_the_simulator(tmp_path, run_benchmark):
    out = tmp_path / "ceiling.json"
    small = ["--horizon", "2", "--population", "4", "--num-elites", "2", "--iterations", "1"]
    argv = ["--env", "halfcheetah_m_d", "--budget", "paper_body_mass", "--episode-len", "1",
            "--train-settings", "1", "--test-settings", "1", "--out", str(out), "--no-progress",
            *small]  # fmt: skip
    run_benchmark("planner_ceiling", argv)
    record = json.loads(out.read_text())
    assert record["budget"] == "paper_body_mass" and record["gym_kwargs"] == {"mass_scales": "body_mass"}
