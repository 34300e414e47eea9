"""The training entry point: a smoke run end to end, kill and resume, one-line errors, offline wandb."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import pytest
import torch
import torchrl.envs.transforms._base as torchrl_transforms
from tensordict.nn import TensorDictModule
from torchrl.envs import TransformedEnv

from torchrl_domino import keys
from torchrl_domino.planners import icem_optimize
from torchrl_domino.train import build_trainer, main
from torchrl_domino.training import DominoEnvFactory, NonFiniteLossError, RunLogger, checkpoint_path
from torchrl_domino.training.collection import IterationCollector
from torchrl_domino.training.config.checks import ConfigError, compose_config, group_options
from torchrl_domino.training.run.logged_history import log_pending


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory, run_train, smoke) -> tuple[Path, subprocess.CompletedProcess]:
    run_dir = tmp_path_factory.mktemp("smoke") / "run"
    return run_dir, run_train(*smoke, f"hydra.run.dir={run_dir}")


def test_smoke_run_prints_the_table_and_fills_the_run_dir(
    smoke_run, smoke, csv_steps, package_globals_pickled
):
    run_dir, done = smoke_run
    lines = done.stdout.splitlines()
    assert lines[0] == f"run directory: {run_dir}"  # where the run goes, first and last
    assert lines[-1] == f"run directory: {run_dir} (table.txt, results.json, train.log, checkpoints/)"
    machine, dtype, title = lines[1:4]  # the machine and the compute dtype, then the table's title
    assert machine.startswith("machine: ") and " | native bf16: " in machine
    assert dtype == "compute dtype: planner float32 as asked; update float32 as asked"  # the smoke budget's
    assert title.startswith("domino on domino_envs/Pendulum-m-l-v0, budget smoke, seed 0: 3 iterations, ")
    assert title.endswith(" s") and ", 120 frames, " in title  # the header quickstart shows
    log = (run_dir / "train.log").read_text()
    assert f"run directory: {run_dir}" in log and "test     mean" in log
    assert all(line in log for line in (machine, dtype, title))
    assert "split  setting  mass  length  return  1-step MSE  k-step MSE" in done.stdout
    assert " test     mean " in done.stdout and "train     mean " in done.stdout
    summary = json.loads((run_dir / "results.json").read_text())
    # smoke: 3 iterations x 2 trajectories x 20 steps
    assert (summary["iteration"], summary["frames"], summary["buffer_size"]) == (3, 120, 120)
    assert summary["overrides"] == list(smoke)  # hydra.run.dir is Hydra's own, kept in .hydra/hydra.yaml
    assert summary["commit"] is None or len(summary["commit"].split("+")[0]) == 40  # what made the run
    assert summary["machine"]["cpu_capability"] and isinstance(summary["machine"]["native_bf16"], bool)
    assert {"cpu_model", "torch_threads", "gpu"} <= set(summary["machine"])
    assert summary["compute_dtype"]["planner"] == dtype.split("planner ", 1)[1].split(";")[0]
    assert (run_dir / ".hydra" / "config.yaml").is_file() and checkpoint_path(run_dir).is_file()
    assert package_globals_pickled(checkpoint_path(run_dir)) == set()  # loads whatever module moves
    assert csv_steps(run_dir, "eval/test/return") == [0, 1, 2]
    last_scalars = summary["history"][-1]["scalars"]
    assert all(last_scalars[f"time/{phase}"] > 0 for phase in ("collect", "train", "evaluate"))
    test_rows = [r for r in summary["history"][-1]["results"] if r["split"] == "test"]
    assert len(test_rows) == 2 and all(r["episode_len"] == 20 for r in test_rows)


def test_a_killed_run_resumes_to_the_state_of_an_uninterrupted_one(
    tmp_path,
    smoke,
    run_train,
    train_command,
    kill_after_first_checkpoint,
    assert_same_state,
    csv_steps,
    untimed_history,
):
    overrides = [*smoke, "algo.iterations=6"]  # six iterations: room to kill between checkpoints
    reference_dir, run_dir = tmp_path / "uninterrupted", tmp_path / "killed"
    run_train(*overrides, f"hydra.run.dir={reference_dir}")
    command = train_command(*overrides, f"hydra.run.dir={run_dir}")
    killed_at = kill_after_first_checkpoint(command, run_dir)["iteration"]
    assert 1 <= killed_at < 6, f"killed after {killed_at} iterations"
    assert not (run_dir / "results.json").exists()

    run_train(f"resume={run_dir}")
    resumed = json.loads((run_dir / "results.json").read_text())
    reference = json.loads((reference_dir / "results.json").read_text())
    for key in ("iteration", "frames", "gradient_steps", "buffer_size"):
        assert resumed[key] == reference[key], key
    assert csv_steps(run_dir, "eval/test/return") == list(range(6))  # each iteration logged exactly once
    # the state, bit for bit: every weight (and normaliser buffer) of the encoders and the dynamics,
    # the optimizers' moments and steps, the replay buffer's steps, and the torch RNGs (global, the
    # planner's, the sampler's) left for a next iteration, and numpy's and python's global states (the
    # entry point seeds them; a resumed run restores them).
    final, uninterrupted = (
        torch.load(checkpoint_path(d), weights_only=False) for d in (run_dir, reference_dir)
    )
    for key in ("modules", "optimizers", "buffer"):
        assert_same_state(final[key], uninterrupted[key], key)
    assert_same_state(final["rng"], uninterrupted["rng"], "rng")
    assert len(final["buffer"]) == reference["buffer_size"] == 6 * 40
    # and every evaluation's numbers, the last one's (what the table shows) included
    assert_same_state(untimed_history(resumed), untimed_history(reference), "history")
    assert resumed["history"][-1]["scalars"].keys() == reference["history"][-1]["scalars"].keys()


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        (
            ["loss=dominoo"],
            "loss=dominoo is not an option; choose one of cadm, domino, domino_factored, mino, none, oracle, "
            "ria, tmcl",
        ),
        (["env=walker"], "env=walker is not an option; choose one of ant_m_d,"),
        (["algo.epoch=3"], "unknown config key 'algo.epoch'; the keys at 'algo' are: "),
        (["algo.epochs=many"], "algo.epochs='many' has type str; expected int (the recipe's value is 50)"),
        (["planner.adaptive=maybe"], "planner.adaptive='maybe' has type str; expected bool"),
        (["env.env_id=domino_envs/Walker-v0", "logger=none"], "unknown env id 'domino_envs/Walker-v0'"),
        (["env.episode_len=12", "logger=none"], "env.episode_len=12 is too short for one training window"),
        (["algo.collect_chunk=15", "logger=none"], "algo.collect_chunk=15 must divide env.episode_len=200"),
        (
            ["budget=smoke", "algo.eval_episode_len=21"],
            "algo.eval_episode_len=21 is longer than env.episode_len=20",
        ),
        (
            ["recipe=ppo_domino", "budget=official"],
            "budget=official has no sizes for algo=ppo; choose one of",
        ),
        (
            ["budget=smoke", "algo.dynamics_weight_decays=[-1]"],
            "dynamics_weight_decays=[-1.0] is not allowed",
        ),
        (
            ["algo.interim_eval_test_settings=0", "logger=none"],
            "algo.interim_eval_test_settings=0 must be a positive int",
        ),
        (["resume=/nonexistent/run"], "resume=/nonexistent/run: no /nonexistent/run/.hydra/overrides.yaml"),
        (
            ["planner.compute_dtype=float8"],
            "planner.compute_dtype='float8' is not allowed; choose one of auto, float32, bfloat16, float16",
        ),
        (
            ["loss.negatives=inbatch"],
            "loss.negatives: negatives='inbatch' is not allowed; choose one of sampled,",
        ),
        (["loss.cross_weight=-1"], "loss.cross_weight: cross_weight=-1.0 must be >= 0"),
        (
            ["loss.cross_estimator=hsik"],
            "loss.cross_estimator: cross_estimator='hsik' is not allowed; choose one",
        ),
        (["seed=-1"], "seed=-1 is not allowed; choose an integer >= 0"),
        (["seed=1.5"], "seed=1.5 has type float; expected int"),
        # values only the build checks (Hydra has made the run directory by then): it is removed again
        (["budget=smoke", "algo.epochs=-3"], "epochs=-3 must be a positive int"),
        (["budget=smoke", "planner.horizon=0"], "horizon=0 must be a positive int"),
        (["budget=smoke", "encoder.history_len=0"], "history_len=0 must be a positive int"),
    ],
)
def test_bad_input_gives_a_one_line_error_before_any_work(overrides, expected, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["domino-train"])
    run_dir = tmp_path / "run"
    with pytest.raises(SystemExit) as error:
        main([*overrides, f"hydra.run.dir={run_dir}"] if "resume" not in overrides[0] else overrides)
    message = str(error.value.code)
    assert message.startswith("error: ") and "\n" not in message
    assert expected in message
    assert not run_dir.exists()  # nothing left behind: the corrected command into it just runs


@pytest.mark.parametrize("encoder", ["set", "mlp"])
def test_both_encoder_architectures_train_in_the_model_based_recipe(encoder, tmp_path):
    cfg = compose_config(["budget=smoke", "logger=none", "progress=false", f"encoder={encoder}"])
    trainer = build_trainer(cfg, tmp_path)
    trainer.train()
    body = {"set": "SetHistoryBody", "mlp": "FlatHistoryBody"}[encoder]
    assert trainer.model.context_encoder.architecture == encoder
    assert type(trainer.model.trajectory_encoder.module.body).__name__ == body  # h_w follows g_phi
    assert trainer.counters.iteration == 3


ENVS = ["pendulum_m_l", "cartpole_swingup_f_l", "halfcheetah_m_d", "ant_m_d", "slim_humanoid_m_d",
        "hopper_m_d", "crippled_ant_m_d", "crippled_halfcheetah_m_d"]  # fmt: skip


# Seed 0 on every env; seeds 1 and 2 on one classic and one MuJoCo env (each run is a full in-process
# smoke run: all 24 pairs cost about 100 s of the suite).
ENV_SEEDS = [(env, 0) for env in ENVS] + [
    (env, seed) for env in ("pendulum_m_l", "halfcheetah_m_d") for seed in (1, 2)
]


@pytest.mark.parametrize(("env", "seed"), ENV_SEEDS)
def test_the_smoke_budget_runs_on_every_env(env, seed, tmp_path):
    """Seed 0 used to draw one setting in both workers on four MuJoCo envs: no negatives, a crash."""
    cfg = compose_config(["budget=smoke", "logger=none", "progress=false", f"env={env}", f"seed={seed}"])
    torch.manual_seed(seed)  # as the entry point does
    trainer = build_trainer(cfg, tmp_path)
    results = trainer.train()
    assert trainer.counters.iteration == 3 and trainer.counters.frames == 120
    assert [r.split for r in results] == ["train", "test", "test"]
    stored = trainer.buffer[: len(trainer.buffer)]
    per_iteration = stored["setting_id"].reshape(3, -1)  # iterations' settings, workers' episodes
    assert all(len(ids.unique()) == 2 for ids in per_iteration)  # two settings in every iteration


@pytest.mark.parametrize("env", ENVS)
def test_planner_icem_runs_the_smoke_budget_on_every_env(env, tmp_path, monkeypatch):
    import torchrl_domino.planners.cem as cem

    calls = []
    monkeypatch.setattr(cem, "icem_optimize", lambda *a, **k: calls.append(k) or icem_optimize(*a, **k))
    cfg = compose_config(["budget=smoke", "logger=none", "progress=false", f"env={env}", "planner=icem"])
    trainer = build_trainer(cfg, tmp_path)
    results = trainer.train()
    assert trainer.counters.iteration == 3 and all(math.isfinite(r.episode_return) for r in results)
    assert calls and any(call["carried_elites"] is not None for call in calls)  # elites carried


def test_an_ensemble_with_particles_runs_the_smoke_budget(tmp_path):
    overrides = ["dynamics.ensemble_size=3", "planner.num_particles=3", "env=halfcheetah_m_d"]
    cfg = compose_config(["budget=smoke", "logger=none", "progress=false", *overrides])
    trainer = build_trainer(cfg, tmp_path)
    trainer.train()
    assert trainer.counters.iteration == 3 and trainer.planner.num_particles == 3


def test_a_preset_without_infonce_needs_no_negatives_and_one_with_it_is_refused(tmp_path, monkeypatch):
    one_trajectory = ["budget=smoke", "logger=none", "progress=false"]
    one_trajectory.append("algo.trajectories_per_iteration=1")  # a single setting per iteration
    cfg = compose_config(["loss=tmcl", *one_trajectory, "algo.iterations=1"])
    trainer = build_trainer(cfg, tmp_path)
    trainer.train()
    assert trainer.counters.gradient_steps > 0 and not trainer.sampler.contrastive
    monkeypatch.setattr(sys, "argv", ["domino-train"])
    with pytest.raises(SystemExit) as error:
        main(["loss=domino", *one_trajectory, f"hydra.run.dir={tmp_path / 'refused'}"])
    assert str(error.value.code) == (
        "error: algo.trajectories_per_iteration=1 must be >= 2 x episodes_per_setting = 2: InfoNCE needs "
        "trajectories of at least two settings (presets without InfoNCE need only 1)"
    )
    assert not (tmp_path / "refused" / "checkpoints").exists()


def test_a_directory_that_holds_a_run_is_refused_unless_overwrite(
    smoke_run, tmp_path, smoke, run_train, train_command
):
    run_dir, _ = smoke_run
    before = {p: p.stat().st_mtime_ns for p in run_dir.rglob("*") if p.is_file()}
    done = subprocess.run(
        train_command(*smoke, f"hydra.run.dir={run_dir}"), capture_output=True, text=True, timeout=600
    )
    assert done.returncode != 0
    assert done.stderr.strip().splitlines()[-1] == (
        f"error: hydra.run.dir={run_dir} already holds a run (.hydra, train.log, checkpoints, results.json, "
        f"table.txt, csv); continue it with resume={run_dir}, pick another directory, or pass "
        "overwrite=true to replace it"
    )
    assert {p: p.stat().st_mtime_ns for p in run_dir.rglob("*") if p.is_file()} == before  # untouched

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    (copy / "notes.txt").write_text("mine")
    (copy / "csv" / "scalars" / "stale.csv").write_text("0,1\n")
    run_train(*smoke, "algo.iterations=1", "overwrite=true", f"hydra.run.dir={copy}")
    assert json.loads((copy / "results.json").read_text())["iteration"] == 1  # a new run, from scratch
    assert not (copy / "csv" / "scalars" / "stale.csv").exists()  # the earlier run's files are gone
    assert (copy / "notes.txt").read_text() == "mine"  # and nothing else was touched


def _recipe_env_pairs() -> list[tuple[str, str]]:
    """Every recipe with a 0.5M-step classic env and a 5M-step MuJoCo one, and every env with one
    model-based and one model-free recipe (all 20 × 9 pairs took 40 s of the suite; a recipe and an env
    meet only in the budget's per-env values, which these pairs cover)."""
    recipes = [recipe for recipe in group_options("recipe") if recipe != "pearl"]  # test_pearl.py's
    pairs = {(recipe, env) for recipe in recipes for env in ("pendulum_m_l", "halfcheetah_m_d")}
    pairs |= {(recipe, env) for recipe in ("mb_domino", "ppo_domino") for env in group_options("env")}
    return sorted(pairs)


def test_every_recipe_and_every_env_compose():
    for recipe, env in _recipe_env_pairs():
        algo, _, method = recipe.partition("_")
        method, noadapt, _ = method.partition("_noadapt")  # mb_<method>_noadapt: without head selection
        cfg = compose_config([f"recipe={recipe}", f"env={env}"])
        if algo == "mb":
            assert cfg.loss.preset == method
            assert cfg.planner.adaptive is not (bool(noadapt) or method == "ria")
            assert (cfg.algo.iterations, cfg.algo.epochs, cfg.planner.population) == (10, 50, 200)
            assert cfg.env.episode_len == 200  # App. D.1's trajectories
        else:
            # full episodes, as Table 1 reports them
            assert cfg.env.episode_len == gym.spec(cfg.env.env_id).max_episode_steps
            assert cfg.algo._target_.endswith("PPOTrainer")
            frames = 500_000 if env in ("pendulum_m_l", "cartpole_swingup_f_l") else 5_000_000
            assert cfg.algo.total_frames == frames  # App. D.2, through the resolver
            assert (cfg.algo.rollout_len, cfg.algo.epochs, cfg.algo.minibatches) == (200, 8, 4)
            assert cfg.encoder.get("source", "pretrain") == ("none" if method == "none" else "pretrain")
        if method == "oracle":
            assert cfg.encoder._target_.endswith("OracleContextEncoder")


@pytest.mark.parametrize("algo", ["mb", "ppo"])
@pytest.mark.parametrize("budget", group_options("budget"))
def test_every_budget_exists_for_both_algos_and_is_in_the_docs(algo, budget):
    recipes_doc = (Path(__file__).resolve().parents[1] / "docs" / "recipes.md").read_text()
    assert f"| `{budget}` |" in recipes_doc
    assert f"mb_{budget}" in group_options("algo_budget")  # every budget is a model-based one
    if f"{algo}_{budget}" not in group_options("algo_budget"):  # model-based only: official, its cells
        with pytest.raises(
            ConfigError, match=rf"^budget={budget} has no sizes for algo={algo}; choose one of "
        ):
            compose_config([f"recipe={algo}_domino", f"budget={budget}", "logger=none"])
        return
    cfg = compose_config([f"recipe={algo}_domino", f"budget={budget}", "logger=none"])
    assert cfg.budget == budget
    if (algo, budget) == ("mb", "medium"):
        assert (cfg.algo.iterations, cfg.algo.trajectories_per_iteration, cfg.planner.horizon) == (5, 6, 20)


def test_a_nan_loss_stops_the_run_and_keeps_the_last_checkpoint(tmp_path):
    cfg = compose_config(["budget=smoke", "logger=none", "progress=false"])
    trainer = build_trainer(cfg, tmp_path)
    trainer.iterations = 1
    trainer.train()
    saved = checkpoint_path(tmp_path).read_bytes()

    trainer = build_trainer(cfg, tmp_path)
    trainer.resume()
    trainer.iterations = 2
    prediction = trainer.model.loss.prediction_loss
    original = prediction.forward
    prediction.forward = lambda td: original(td).set("loss_prediction", torch.tensor(float("nan")))
    with pytest.raises(NonFiniteLossError, match="loss_prediction became nan in iteration 1"):
        trainer.train()
    assert checkpoint_path(tmp_path).read_bytes() == saved


def test_a_kill_while_logging_leaves_each_step_in_the_csv_once(tmp_path, csv_steps):
    """The window CI hit: killed after the checkpoint, with part of an entry's rows in the CSV and no
    marker for it. The resumed run logs the entry again; the torn rows must not stay beside it."""
    history = [
        {"scalars": {"eval/test/return": -150.0 + i, "eval/train/return": -140.0 + i}} for i in range(3)
    ]
    logger = RunLogger(tmp_path, wandb=False, csv=True)
    log_pending(tmp_path, logger, history[:2])
    logger.log({"eval/test/return": -148.0}, step=2)  # the kill: one key of entry 2 written
    scalars = tmp_path / "csv" / "scalars"
    with open(scalars / "eval" / "train" / "return.csv", "a") as torn:
        torn.write("2,-13")  # and a line cut short
    resumed = RunLogger(tmp_path, wandb=False, csv=True)
    log_pending(tmp_path, resumed, history)
    for key in ("eval/test/return", "eval/train/return"):
        assert csv_steps(tmp_path, key) == [0, 1, 2], key
    assert (scalars / "eval" / "train" / "return.csv").read_text().splitlines()[-1] == "2,-138.0"
    log_pending(tmp_path, resumed, history)  # nothing pending: nothing rewritten or repeated
    assert csv_steps(tmp_path, "eval/test/return") == [0, 1, 2]
    # the marker is replaced, never truncated in place: a kill mid-write leaves the old count readable
    marker = tmp_path / "checkpoints" / "logged_entries"
    inode = marker.stat().st_ino
    log_pending(tmp_path, resumed, history)
    assert marker.read_text() == "3" and marker.stat().st_ino != inode


def test_wandb_runs_offline_in_the_run_dir_and_leaves_the_environment_alone(tmp_path, csv_steps):
    before = dict(os.environ)
    logger = RunLogger(tmp_path, exp_name="test", wandb=True, csv=True, config={"seed": 0})
    assert dict(os.environ) == before  # TorchRL's WandbLogger sets WANDB_MODE; we restore it
    logger.log({"eval/test/return": -150.0}, step=0)
    logger.log({"eval/test/return": -120.0}, step=1)
    logger.close(wait_for_files=True)
    assert dict(os.environ) == before
    (run_file,) = tmp_path.glob("wandb/offline-run-*/run-*.wandb")
    assert b"eval/test/return" in run_file.read_bytes()
    assert csv_steps(tmp_path, "eval/test/return") == [0, 1]
    sync = subprocess.run(
        [sys.executable, "-m", "wandb", "sync", "--dry-run", str(run_file.parent)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert sync.returncode == 0 and "Would sync 1 run" in sync.stdout + sync.stderr


def test_hydra_flags_pass_through(tmp_path, train_command):
    done = subprocess.run(
        train_command("--cfg", "job", "budget=smoke", f"hydra.run.dir={tmp_path / 'run'}"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "trajectories_per_iteration: 2" in done.stdout  # the composed config, printed
    assert "budget: smoke" in done.stdout and "budget: {}" not in done.stdout
    assert not (tmp_path / "run").exists()  # and nothing run


def test_a_run_that_finds_a_checkpoint_in_its_hydra_dir_keeps_its_own_hydra_files(tmp_path):
    """A default-named directory can collide (same second, same overrides): run() finds the earlier
    checkpoint after Hydra wrote this run's .hydra/; overwrite=true clears the earlier run's files only."""
    from torchrl_domino.training.run.run_dir import HYDRA_FILES, RunDirError, claim_run_dir

    for name in (".hydra", "checkpoints", "csv"):
        (tmp_path / name).mkdir()
    (tmp_path / ".hydra" / "overrides.yaml").write_text("[]")
    (tmp_path / "results.json").write_text("{}")
    with pytest.raises(RunDirError, match=r"already holds a run \(checkpoints, results.json, csv\)"):
        claim_run_dir(tmp_path, overwrite=False, ignore=HYDRA_FILES)
    claim_run_dir(tmp_path, overwrite=True, ignore=HYDRA_FILES)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hydra"]
    assert (tmp_path / ".hydra" / "overrides.yaml").is_file()


def test_the_planner_plans_every_trajectory_in_one_call_and_interim_evaluations_are_smaller(tmp_path):
    cfg = compose_config(
        [
            "budget=smoke",
            "logger=none",
            "progress=false",
            "algo.trajectories_per_iteration=4",
            "algo.interim_eval_train_settings=1",
            "algo.interim_eval_test_settings=1",
            "algo.eval_train_settings=2",
            "algo.eval_test_settings=3",
        ]
    )
    trainer = build_trainer(cfg, tmp_path)
    batch_sizes = []
    plan = trainer.planner.plan

    def recording_plan(obs, *args, **kwargs):
        batch_sizes.append(obs.shape[0])
        return plan(obs, *args, **kwargs)

    trainer.planner.plan = recording_plan
    trainer.train()
    # Iteration 0 collects at random; the planner collects in iterations 1 and 2 (4 envs a call, once
    # a step: the run's one Collector does not call it at construction) and evaluates 1 + 1, 1 + 1,
    # then 2 + 3.
    steps = cfg.env.episode_len
    assert set(batch_sizes) == {2, 4, 5}
    assert batch_sizes.count(2) == 2 * steps and batch_sizes.count(5) == steps
    assert batch_sizes.count(4) == 2 * steps
    splits = [[row["split"] for row in entry["results"]] for entry in trainer.counters.history]
    assert splits == [["train", "test"], ["train", "test"], ["train", "train", "test", "test", "test"]]


EPISODE_LEN, CHUNK = 20, 10


def _iteration_collector(random_frames: int = 0, traj_count: int = 0) -> IterationCollector:
    factory = DominoEnvFactory("domino_envs/Pendulum-m-l-v0", episode_len=EPISODE_LEN, history_len=10)
    space = factory.info().confounder_space
    return IterationCollector(
        factory.planning_env(2), _FEEDBACK, space, 1, EPISODE_LEN, CHUNK, random_frames, traj_count
    )


_FEEDBACK = TensorDictModule(  # a deterministic policy: what is collected depends on the envs only
    lambda obs: (-2 * obs[..., 2:]).clamp(-2, 2), in_keys=[keys.OBSERVATION], out_keys=[keys.ACTION]
)


def test_one_collector_gives_each_iteration_whole_fresh_episodes_with_unique_ids():
    run = _iteration_collector(random_frames=2 * EPISODE_LEN)
    try:
        first, second = run.collect(seed=1), run.collect(seed=2)
    finally:
        run.close()
    # episodes 2 and 3 are the auto-reset's after the first iteration's last step: dropped unstored
    for data, ids in ((first, [0, 1]), (second, [4, 5])):
        per_env = data.reshape(2, EPISODE_LEN)  # env by env, each one whole episode
        assert (per_env[keys.TRAJ_IDS] == torch.tensor(ids)[:, None]).all()
        done = per_env["next", "done"].squeeze(-1)
        assert done[:, -1].all() and not done[:, :-1].any()
        assert per_env["setting_id"][:, 0].unique().numel() == 2  # two scheduled settings
    assert not torch.equal(first[keys.ACTION], _FEEDBACK(first.clone())[keys.ACTION])  # init_random_frames
    assert torch.equal(second[keys.ACTION], _FEEDBACK(second.clone())[keys.ACTION])  # then the policy
    assert run.traj_count == 8


def test_a_new_collector_from_the_count_collects_what_the_running_one_collects(assert_same_state):
    """What a resumed run does: a fresh collector starting at the checkpointed count, at iteration 1."""
    run = _iteration_collector()
    try:
        run.collect(seed=1)
        count = run.traj_count
        continued = run.collect(seed=2)
    finally:
        run.close()
    resumed = _iteration_collector(traj_count=count)
    try:
        assert_same_state(resumed.collect(seed=2), continued, "iteration 1")
    finally:
        resumed.close()


@pytest.mark.parametrize("recipe", ["mb_domino", "ppo_none", "pearl"])
def test_the_envs_each_algorithm_builds_are_flat_and_raise_no_torchrl_warning(recipe, tmp_path, monkeypatch):
    # TorchRL warns once per process of a TransformedEnv built around one without auto_unwrap
    monkeypatch.setattr(torchrl_transforms, "_AUTO_UNWRAP_WARNING_EMITTED", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if recipe == "mb_domino":  # the collector's TrajCounter over the planning env
            envs = [_iteration_collector().env]
        else:
            cfg = compose_config([f"recipe={recipe}", "budget=smoke", "logger=none", "progress=false"])
            trainer = build_trainer(cfg, tmp_path)
            built = [trainer.collection_env(), trainer.evaluation_env()] if recipe == "ppo_none" else []
            envs = [*built, trainer.evaluation_env()] if recipe == "pearl" else built
            envs += [trainer.with_context(trainer.env_factory.collection_env())]
    for env in envs:
        assert not isinstance(env.base_env, TransformedEnv)  # one TransformedEnv over the gym env
    nested = [str(w.message) for w in caught if "TransformedEnv" in str(w.message)]
    assert not nested, nested
