"""Hardening: unreadable checkpoints, one run per directory, and MuJoCo models loaded without the
``settotalmass`` warning (at exactly the same masses)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.envs.registration import load_env_creator
from hydra.types import RunMode
from omegaconf import OmegaConf

import domino_envs
import torchrl_domino.train as train
from torchrl_domino.training import CheckpointError, load_checkpoint
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.run.checkpoint import save_checkpoint
from torchrl_domino.training.run.run_dir import LOCK_FILE, RUN_FILES, RunDirInUseError, RunLock, lock_run_dir

SMOKE = ["budget=smoke", "logger=csv", "progress=false"]


def train_command(*overrides: str) -> list[str]:
    return [sys.executable, "-m", "torchrl_domino.train", *overrides]


def one_line_error(error: pytest.ExceptionInfo) -> str:
    message = str(error.value.code if isinstance(error.value, SystemExit) else error.value)
    assert "\n" not in message, message
    return message


def fake_hydra(monkeypatch: pytest.MonkeyPatch, run_dir: Path, mode: RunMode) -> None:
    """``run()`` reads its directory and mode from Hydra; these tests stop before anything else."""
    config = SimpleNamespace(runtime=SimpleNamespace(output_dir=str(run_dir)), mode=mode)
    monkeypatch.setattr(train, "HydraConfig", SimpleNamespace(get=lambda: config))


# -- checkpoints -------------------------------------------------------------------------------------


def a_run_with_a_checkpoint(run_dir: Path) -> Path:
    """A run directory as ``resume=`` finds it: the saved overrides and a checkpoint."""
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "overrides.yaml").write_text("- budget=smoke\n")
    return save_checkpoint(run_dir, {"weights": torch.arange(50_000.0), "counters": {"iteration": 3}})


def truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


@pytest.mark.parametrize(
    "damage",
    [truncate, lambda p: p.write_bytes(b""), lambda p: p.write_bytes(b"not a checkpoint\n" * 40)],
    ids=["truncated", "empty", "garbage"],
)
def test_an_unreadable_checkpoint_is_a_one_line_error_naming_the_file(damage, tmp_path):
    path = a_run_with_a_checkpoint(tmp_path)
    damage(path)
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(tmp_path)
    message = one_line_error(error)
    assert message.startswith(f"checkpoint {path} is unreadable (truncated or corrupt: ")
    assert message.endswith("); restore it from a copy, or start the run over with overwrite=true")


def test_resume_of_a_truncated_checkpoint_stops_before_hydra_starts(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["domino-train"])
    path = a_run_with_a_checkpoint(tmp_path)
    truncate(path)
    with pytest.raises(SystemExit) as error:
        train.main([f"resume={tmp_path}"])
    assert one_line_error(error).startswith(f"error: checkpoint {path} is unreadable (truncated or corrupt: ")
    assert sorted(p.name for p in (tmp_path / ".hydra").iterdir()) == ["overrides.yaml"]  # untouched


def test_a_multirun_that_finds_a_truncated_checkpoint_fails_that_run_with_one_line(tmp_path, monkeypatch):
    """The sweep's auto-resume path: run() checks the checkpoint before building anything."""
    path = a_run_with_a_checkpoint(tmp_path)
    truncate(path)
    fake_hydra(monkeypatch, tmp_path, RunMode.MULTIRUN)
    monkeypatch.setattr(train, "build_trainer", lambda *args, **kwargs: pytest.fail("built a trainer"))
    with pytest.raises(train.RunFailedError) as error:
        train.run(OmegaConf.create({"resume": None, "seed": 0, "overwrite": False}))
    assert one_line_error(error).startswith(f"checkpoint {path} is unreadable (truncated or corrupt: ")


def test_a_failed_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = save_checkpoint(tmp_path, {"weights": torch.ones(1000), "counters": {"iteration": 1}})
    before = path.read_bytes()
    real_save = torch.save

    def save_half_then_fail(obj, file, *args, **kwargs):
        real_save(obj, file, *args, **kwargs)
        file.seek(file.tell() // 2)
        file.truncate()
        raise OSError("No space left on device")

    monkeypatch.setattr(torch, "save", save_half_then_fail)
    with pytest.raises(OSError, match="No space left"):
        save_checkpoint(tmp_path, {"weights": torch.zeros(1000), "counters": {"iteration": 2}})
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]  # no temporary file left
    assert load_checkpoint(tmp_path)["counters"] == {"iteration": 1}

    monkeypatch.setattr(torch, "save", real_save)
    save_checkpoint(tmp_path, {"weights": torch.zeros(1000), "counters": {"iteration": 2}})
    assert load_checkpoint(tmp_path)["counters"] == {"iteration": 2}


# -- one run per directory ---------------------------------------------------------------------------

HOLD_LOCK = textwrap.dedent(
    """
    import sys, time
    from torchrl_domino.training.run.run_dir import lock_run_dir
    lock_run_dir(sys.argv[1])
    print("locked", flush=True)
    time.sleep(600)
    """
)


@pytest.fixture
def lock_holder(tmp_path):
    """A process that holds ``tmp_path/run``'s lock until the test kills it."""
    run_dir = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(run_dir)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert process.stdout.readline().strip() == "locked"
        yield run_dir, process
    finally:
        process.kill()
        process.wait()


def in_use(run_dir: Path, pid: int) -> str:
    return f"{run_dir} is in use by a live run (pid {pid}); wait for it, or pick another directory"


def test_a_live_run_holds_its_directory(lock_holder, monkeypatch):
    run_dir, holder = lock_holder
    with pytest.raises(RunDirInUseError) as error:
        lock_run_dir(run_dir)
    assert one_line_error(error) == in_use(run_dir, holder.pid)

    monkeypatch.setattr(sys, "argv", ["domino-train"])
    with pytest.raises(SystemExit) as error:  # from the command line: before Hydra writes anything
        train.main([*SMOKE, f"hydra.run.dir={run_dir}", "overwrite=true"])
    assert one_line_error(error) == f"error: {in_use(run_dir, holder.pid)}"
    assert sorted(p.name for p in run_dir.iterdir()) == [LOCK_FILE]

    fake_hydra(monkeypatch, run_dir, RunMode.RUN)  # run() itself refuses too, before any work
    monkeypatch.setattr(train, "build_trainer", lambda *args, **kwargs: pytest.fail("built a trainer"))
    with pytest.raises(SystemExit) as error:
        train.run(OmegaConf.create({"resume": None, "seed": 0, "overwrite": False}))
    assert one_line_error(error) == f"error: {in_use(run_dir, holder.pid)}"

    fake_hydra(monkeypatch, run_dir, RunMode.MULTIRUN)  # a sweep fails that one run, and goes on
    with pytest.raises(train.RunFailedError) as error:
        train.run(OmegaConf.create({"resume": None, "seed": 0, "overwrite": False}))
    assert one_line_error(error) == f"{in_use(run_dir, holder.pid)} (run directory: {run_dir})"


def test_a_killed_run_leaves_no_stuck_lock(lock_holder):
    run_dir, holder = lock_holder
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    with RunLock(run_dir) as lock:
        assert lock.held
        assert (run_dir / LOCK_FILE).read_text() == f"{os.getpid()}\n"
    with lock_run_dir(run_dir):  # released on exit, so it can be taken again
        pass


def test_the_lock_file_is_not_a_run_file():
    """A directory holding only a lock file holds no run, and ``overwrite=true`` never removes the lock
    (another process may hold it)."""
    assert LOCK_FILE not in RUN_FILES


def test_a_training_run_holds_its_directory_and_a_kill_frees_it(tmp_path, monkeypatch):
    """The one subprocess smoke run: refused while alive, free once SIGKILLed."""
    run_dir = tmp_path / "run"
    process = subprocess.Popen(
        train_command(*SMOKE, f"hydra.run.dir={run_dir}"), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 300
        lock_file = run_dir / LOCK_FILE
        while not (lock_file.is_file() and lock_file.read_text().strip() == str(process.pid)):
            assert process.poll() is None, process.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "the run took no lock in 300 s"
            time.sleep(0.05)
        monkeypatch.setattr(sys, "argv", ["domino-train"])
        with pytest.raises(SystemExit) as error:
            train.main([f"hydra.run.dir={run_dir}", *SMOKE])
        assert one_line_error(error) == f"error: {in_use(run_dir, process.pid)}"
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    deadline = time.monotonic() + 30  # forked helpers of the run, if any, go with it
    while True:
        try:
            lock_run_dir(run_dir).release()
            break
        except RunDirInUseError:
            assert time.monotonic() < deadline, "the lock outlived the killed run"
            time.sleep(0.1)


# -- MuJoCo's settotalmass warning -------------------------------------------------------------------

MUJOCO_IDS = [  # the eight envs built on a gymnasium MuJoCo model (all but CartPoleSwingUp and Pendulum)
    spec.env_id for spec in domino_envs.ENV_SPECS if issubclass(load_env_creator(spec.entry_point), MujocoEnv)
]


def model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    arrays = {}
    for name in dir(model):
        if not name.startswith("_"):
            value = getattr(model, name)
            if isinstance(value, np.ndarray):
                arrays[name] = value
    return arrays


@pytest.mark.parametrize("env_id", [*MUJOCO_IDS, "HalfCheetah-v5"])
def test_the_models_are_exactly_gymnasiums(env_id):
    """Today's masses (and every other array) are those of ``MjModel.from_xml_path`` on the XML."""
    if env_id.startswith("domino_envs/"):
        env = gym.make(env_id).unwrapped
    else:
        env = domino_envs.make_confounded(env_id).unwrapped
    reference = mujoco.MjModel.from_xml_path(env.fullpath)
    model = env.model
    assert np.array_equal(model.body_mass, reference.body_mass)
    assert np.array_equal(model.body_inertia, reference.body_inertia)
    if "HalfCheetah" in env_id:
        assert model.body_mass.sum() == pytest.approx(14.0, abs=1e-12)  # the XML's settotalmass
    ours, theirs = model_arrays(model), model_arrays(reference)
    assert ours.keys() == theirs.keys()
    differ = [k for k in ours if not np.array_equal(ours[k], theirs[k], equal_nan=True)]
    assert differ == []
    env.close()


WARNING_CHECK = textwrap.dedent(
    """
    import sys
    import gymnasium as gym
    import mujoco
    import domino_envs
    for env_id in sys.argv[1:]:
        gym.make(env_id).close()
    domino_envs.make_confounded("HalfCheetah-v5").close()
    sys.stderr.write("ENVS DONE\\n")
    sys.stderr.flush()
    mujoco.MjModel.from_xml_path(gym.make("HalfCheetah-v5").unwrapped.fullpath)  # the control
    """
)


def test_creating_the_envs_prints_no_settotalmass_warning(tmp_path):
    done = subprocess.run(
        [sys.executable, "-c", WARNING_CHECK, *MUJOCO_IDS],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    ours, control = done.stderr.split("ENVS DONE\n")
    assert "settotalmass" not in ours + done.stdout
    assert "settotalmass" in control  # the way MuJoCo warns is still the way this test looks for it


def test_a_checkpoint_whose_mass_rule_differs_is_refused_and_an_older_one_without_it_resumes(tmp_path):
    trainer = train.build_trainer(compose_config(["recipe=ppo_none", *SMOKE, "logger=none"]), tmp_path)
    state = trainer.state_dict()
    assert state["mass_scales"] == "mass_and_inertia"  # what env.mass_scales was for this run
    save_checkpoint(tmp_path, {**state, "mass_scales": "body_mass"})
    with pytest.raises(ValueError, match=r"'mass_scales': 'body_mass'.*'mass_scales': 'mass_and_inertia'"):
        trainer.resume()
    save_checkpoint(tmp_path, {key: value for key, value in state.items() if key != "mass_scales"})
    trainer.resume()  # made before checkpoints carried the mass rule: not checked
    trainer.close()
