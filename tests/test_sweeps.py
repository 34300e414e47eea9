"""Multirun sweeps on real launchers: joblib (the default), submitit_local (the Slurm path) and Ray on a local
runtime. The default launcher's sweep runs two seeds side by side (one row of the report), the others one
run each (what they add is the launch); a rerun of the same command skips what finished, and a killed
run resumes from its checkpoint."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_domino.reporting.report import find_runs, report
from torchrl_domino.training.config.checks import ConfigError, check_sweep

SWEEP = ["-m", "budget=smoke", "logger=csv", "progress=false"]


def run_names(seeds: int) -> list[str]:
    return [f"budget=smoke,seed={seed}" for seed in range(seeds)]


def sweep(
    sweep_dir: Path, *overrides: str, seeds: int = 2, timeout: int = 600
) -> subprocess.CompletedProcess:
    command = [
        sys.executable,
        "-m",
        "torchrl_domino.train",
        *SWEEP,
        f"seed={','.join(str(seed) for seed in range(seeds))}",
        f"hydra.sweep.dir={sweep_dir}",
        *overrides,
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    return done


def check_runs_and_rerun(sweep_dir: Path, *overrides: str, seeds: int = 2) -> None:
    """Each run has its own directory with results.json and the config; a rerun skips them."""
    names = run_names(seeds)
    for name in names:
        run_dir = sweep_dir / name
        assert (run_dir / "results.json").is_file() and (run_dir / ".hydra" / "config.yaml").is_file()
        assert f"seed: {name[-1]}" in (run_dir / ".hydra" / "config.yaml").read_text()
    written = {name: (sweep_dir / name / "results.json").stat().st_mtime_ns for name in names}
    sweep(sweep_dir, *overrides, seeds=seeds)
    for name in names:  # the job's log: submitit and Ray keep the jobs' stdout apart from ours
        log = (sweep_dir / name / "train.log").read_text()
        assert f"run directory: {sweep_dir / name} (finished: results.json exists; skipped)" in log
        assert (sweep_dir / name / "results.json").stat().st_mtime_ns == written[name]
    lines = report(find_runs([sweep_dir])).splitlines()
    assert len(lines) == 3 and lines[2].startswith(f"| pendulum_m_l | DOMINO | {seeds} | ")  # seeds: one row


def test_a_joblib_sweep_gives_each_run_its_directory_and_a_rerun_skips_them(tmp_path):
    sweep(tmp_path)  # hydra/launcher=joblib is the default
    assert "joblib" in (tmp_path / "multirun.yaml").read_text()
    check_runs_and_rerun(tmp_path)


def test_the_slurm_path_runs_through_submitit_local(tmp_path):
    overrides = ("hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10")
    sweep(tmp_path, *overrides, seeds=1)
    assert (tmp_path / ".submitit").is_dir()  # submitit's own job folders
    check_runs_and_rerun(tmp_path, *overrides, seeds=1)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def ray_head(monkeypatch):
    """A local Ray runtime on 127.0.0.1, started with ``ray start --head`` as on a cluster's head node."""
    pytest.importorskip("ray")
    # A throwaway cluster on the loopback: no token. Ray 2.61 on some machines (seen 2026-12-18) starts in
    # token mode and then refuses to start without ~/.ray/auth_token; set here, the mode reaches the head,
    # the sweep and its workers alike.
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    ray_cli = Path(sys.executable).parent / "ray"
    port = _free_port()
    environment = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    start = [str(ray_cli), "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
             "--include-dashboard=false", "--disable-usage-stats"]  # fmt: skip
    subprocess.run(start, check=True, capture_output=True, timeout=180, env=environment)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True, timeout=120, env=environment)


def test_a_ray_sweep_runs_on_a_running_ray_cluster(tmp_path, ray_head):
    overrides = ("hydra/launcher=ray", f"hydra.launcher.address={ray_head}")
    sweep(tmp_path / "sweep", *overrides, seeds=1)
    check_runs_and_rerun(tmp_path / "sweep", *overrides, seeds=1)


def test_a_killed_run_of_a_sweep_resumes_from_its_checkpoint_when_the_sweep_reruns(
    tmp_path, kill_after_first_checkpoint
):
    command = [sys.executable, "-m", "torchrl_domino.train", "-m", "budget=smoke", "logger=csv",
               "progress=false", "seed=0", f"hydra.sweep.dir={tmp_path}"]  # fmt: skip
    run_dir = tmp_path / "budget=smoke,seed=0"
    # the launcher and its workers, killed together
    killed_at = kill_after_first_checkpoint(command, run_dir, process_group=True)["iteration"]
    assert not (run_dir / "results.json").exists()
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"run directory: {run_dir} (resuming)" in done.stdout + done.stderr
    results = json.loads((run_dir / "results.json").read_text())
    assert results["iteration"] == 3 and killed_at < 3  # the smoke budget's 3 iterations, in all


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["recipe=mb_domino,mb_nope"], "recipe=mb_nope is not an option; choose one of mb_cadm"),
        (["seed=0,1", "algo.lr=0.1,abc"], "algo.lr='abc' has type str; expected float"),
        (["seed=0,-1"], "seed=-1 is not allowed; choose an integer >= 0"),
        (["seed=0,1", "resume=/tmp/x"], "resume= continues one run; rerun a sweep's own command"),
        (["hydra/launcher=slurm"], "hydra/launcher=slurm is not a launcher; choose one of basic, joblib"),
        (["recipe=ppo_domino,mb_domino", "env=mujoco"], "has no reward_fn"),
    ],
)
def test_a_bad_value_anywhere_in_the_grid_stops_the_sweep_before_any_run(overrides, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        check_sweep(overrides)


def test_a_sweep_counts_its_runs():
    assert check_sweep(["recipe=mb_domino,mb_none", "env=pendulum_m_l,halfcheetah_m_d", "seed=0,1,2"]) == 12


def test_a_bad_sweep_is_a_one_line_error_from_the_command_line(tmp_path):
    command = [
        sys.executable,
        "-m",
        "torchrl_domino.train",
        *SWEEP,
        "algo.lr=abc",
        f"hydra.sweep.dir={tmp_path}",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1 and done.stderr.strip().splitlines() == [
        "error: algo.lr='abc' has type str; expected float (the recipe's value is 0.001)"
    ]
    assert not any(tmp_path.iterdir())  # nothing launched
