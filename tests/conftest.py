"""Fixtures shared by the test files.

Every test runs in its own temporary directory, so nothing a test starts (a training run's default
``runs/<date>/...`` directory, wandb's files) can land in the checkout.

No test file imports from another one. What several files need lives here, as fixtures: a helper
function is handed out by a session-scoped fixture that returns it (``run_train``, ``train_command``,
``kill_after_first_checkpoint``, ``assert_same_state``, ``make_batch``, ...), since pytest's rootdir
conftest is loaded by pytest and is not meant to be imported as a module. Constants that a test
file needs at collection time (in a ``parametrize``) stay in that file. A kit of constants and helpers that
two files share whole (``point_mass.py``: the planner's known model; ``synthetic_steps.py``: the sampler's
synthetic trajectories) is a plain module beside them, not a test file. A benchmark script is run, never
imported (``run_benchmark``): the code a test needs from it lives in the package.
"""

from __future__ import annotations

import json
import math
import os
import pickletools
import runpy
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_domino import keys
from torchrl_domino.training import checkpoint_path

SMOKE = ("budget=smoke", "logger=csv", "progress=false")


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist (``./run test`` runs a worker per core), each worker and every training run it
    starts gets one OpenMP thread, set before the workers start so that their torch starts with it:
    workers × torch's default threads oversubscribe the cores, and OpenMP's spin-waiting then makes the
    suite slower than one process. Measured on 2 cores: 9 min with the variable set before start, 19.5
    min with ``torch.set_num_threads(1)`` called inside each worker instead."""
    if getattr(config.option, "numprocesses", None):
        os.environ.setdefault("OMP_NUM_THREADS", "1")


# The files that take longest, run first: a worker runs whole files (``--dist loadfile``) in collection
# order, so a long file collected last would leave the other workers idle at the end.
LONGEST_FIRST = ("test_train.py", "test_sweeps.py", "test_pearl.py", "test_ppo.py", "test_learning.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        name = item.path.name
        return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)  # stable: the order inside a file, and of the other files, stays


@pytest.fixture(autouse=True)
def _run_in_a_temporary_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


# ------------------------------------------------------------------ training runs in a subprocess


def _train_command(*overrides: str) -> list[str]:
    return [sys.executable, "-m", "torchrl_domino.train", *overrides]


def _run_train(*overrides: str, timeout: int = 900) -> subprocess.CompletedProcess:
    done = subprocess.run(_train_command(*overrides), capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def _kill_after_first_checkpoint(command: list[str], run_dir: Path, *, process_group: bool = False) -> dict:
    """Starts ``command`` and SIGKILLs it as soon as ``run_dir``'s first checkpoint exists (with
    ``process_group``, the whole group: a sweep's launcher and its workers); returns the saved counters."""
    process = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=process_group
    )
    deadline = time.monotonic() + 600
    while not checkpoint_path(run_dir).is_file():
        assert process.poll() is None, process.stderr.read().decode()[-2000:]
        assert time.monotonic() < deadline, "no checkpoint after 600 s"
        time.sleep(0.01)
    if process_group:
        os.killpg(process.pid, signal.SIGKILL)
    else:
        process.send_signal(signal.SIGKILL)
    process.wait()
    return torch.load(checkpoint_path(run_dir), weights_only=False)["counters"]


@pytest.fixture(scope="session")
def smoke() -> tuple[str, ...]:
    """The overrides of a smoke run: ``budget=smoke``, CSV logging, no progress bar."""
    return SMOKE


@pytest.fixture(scope="session")
def train_command() -> Callable[..., list[str]]:
    """``train_command(*overrides)``: the ``python -m torchrl_domino.train`` command line."""
    return _train_command


@pytest.fixture(scope="session")
def run_train() -> Callable[..., subprocess.CompletedProcess]:
    """``run_train(*overrides, timeout=900)``: runs the entry point, asserts it exited 0."""
    return _run_train


@pytest.fixture(scope="session")
def kill_after_first_checkpoint() -> Callable[..., dict]:
    """``kill_after_first_checkpoint(command, run_dir, process_group=False)`` → the saved counters."""
    return _kill_after_first_checkpoint


@pytest.fixture(scope="session")
def csv_steps() -> Callable[[Path, str], list[int]]:
    """``csv_steps(run_dir, key)``: the steps logged for ``key`` in the run's CSV logger."""

    def steps(run_dir: Path, key: str) -> list[int]:
        lines = (run_dir / "csv" / "scalars" / f"{key}.csv").read_text().splitlines()
        return [int(line.split(",")[0]) for line in lines]

    return steps


# ------------------------------------------------------------------ comparing a run's state


def _assert_same_state(resumed: Any, reference: Any, where: str = "state") -> None:
    """Asserts two nested states (dicts, lists, tensors, tensordicts, arrays, numbers) are exactly equal:
    ``torch.equal`` for tensors, ``==`` for numbers (NaN equal to NaN); names the first difference."""
    if isinstance(reference, TensorDictBase):
        assert isinstance(resumed, TensorDictBase), f"{where}: {type(resumed).__name__}, not a TensorDict"
        assert resumed.batch_size == reference.batch_size, f"{where}: batch size"
        keys = sorted(reference.keys(True, True), key=str)
        assert sorted(resumed.keys(True, True), key=str) == keys, f"{where}: keys"
        for key in keys:
            _assert_same_state(resumed.get(key), reference.get(key), f"{where}[{key!r}]")
    elif isinstance(reference, torch.Tensor):
        assert isinstance(resumed, torch.Tensor), f"{where}: {type(resumed).__name__}, not a tensor"
        assert resumed.dtype == reference.dtype and resumed.shape == reference.shape, where
        same = torch.equal(resumed, reference)
        if not same and reference.is_floating_point():  # NaN == NaN, bit for bit otherwise
            same = bool(((resumed == reference) | (resumed.isnan() & reference.isnan())).all())
        assert same, f"{where} differs"
    elif isinstance(reference, np.ndarray):
        assert isinstance(resumed, np.ndarray) and np.array_equal(resumed, reference, equal_nan=True), where
    elif isinstance(reference, dict):
        assert isinstance(resumed, dict), f"{where}: {type(resumed).__name__}, not a dict"
        assert sorted(resumed, key=str) == sorted(reference, key=str), f"{where}: keys"
        for key in reference:
            _assert_same_state(resumed[key], reference[key], f"{where}[{key!r}]")
    elif isinstance(reference, list | tuple):
        assert isinstance(resumed, list | tuple) and len(resumed) == len(reference), f"{where}: length"
        for i, (a, b) in enumerate(zip(resumed, reference, strict=True)):
            _assert_same_state(a, b, f"{where}[{i}]")
    elif isinstance(reference, float) and math.isnan(reference):
        assert isinstance(resumed, float) and math.isnan(resumed), f"{where}: {resumed} != nan"
    else:
        assert resumed == reference, f"{where}: {resumed!r} != {reference!r}"


@pytest.fixture(scope="session")
def assert_same_state() -> Callable[..., None]:
    """``assert_same_state(resumed, reference, where="state")``: exact equality of nested states."""
    return _assert_same_state


def _untimed_history(summary: dict) -> list[dict]:
    """A run summary's (``results.json``'s) evaluations without their wall-clock times (the
    ``time/...`` scalars), the only numbers in them that a resume may change."""
    return [
        {**entry, "scalars": {k: v for k, v in entry["scalars"].items() if not k.startswith("time/")}}
        for entry in summary["history"]
    ]


@pytest.fixture(scope="session")
def untimed_history() -> Callable[[dict], list[dict]]:
    """``untimed_history(summary)``: a ``results.json``'s history less its ``time/...`` scalars."""
    return _untimed_history


def _package_globals_pickled(path: Path) -> set[str]:
    """The ``module.name`` of every global that a checkpoint's pickle names (the classes and functions
    ``torch.load(weights_only=False)`` would import) that lives in ``torchrl_domino``."""
    with zipfile.ZipFile(path) as archive:
        (name,) = [n for n in archive.namelist() if n.endswith("data.pkl")]
        data = archive.read(name)
    found, strings = set(), []
    for opcode, arg, _ in pickletools.genops(data):
        if opcode.name in ("SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE"):
            strings.append(arg)
        elif opcode.name == "GLOBAL":
            found.add(arg.replace(" ", "."))
        elif opcode.name == "STACK_GLOBAL":
            found.add(f"{strings[-2]}.{strings[-1]}")
    return {g for g in found if g.split(".")[0] == "torchrl_domino"}


@pytest.fixture(scope="session")
def package_globals_pickled() -> Callable[[Path], set[str]]:
    """``package_globals_pickled(checkpoint)``: the ``torchrl_domino`` classes its pickle names. Empty for
    every trainer's checkpoint (plain containers, tensors, tensordicts, arrays), so moving a module never
    breaks loading an old checkpoint."""
    return _package_globals_pickled


# ------------------------------------------------------------------ hand-made loss batches


BATCH_OBS, BATCH_ACT, BATCH_H, BATCH_F, BATCH_NEG = 3, 1, 10, 5, 7  # Pendulum's sizes, a short history


def _history_td(*batch: int, generator: torch.Generator) -> TensorDict:
    dim = 2 * BATCH_OBS + BATCH_ACT
    return TensorDict(
        {
            "history": torch.randn(*batch, BATCH_H, dim, generator=generator),
            "history_mask": torch.ones(*batch, BATCH_H, dtype=torch.bool),
        },
        batch_size=list(batch),
    )


def _make_batch(batch: int = 8, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    window = TensorDict(
        {
            "observation": torch.randn(batch, BATCH_F, BATCH_OBS, generator=g),
            "action": torch.randn(batch, BATCH_F, BATCH_ACT, generator=g),
            "next_observation": torch.randn(batch, BATCH_F, BATCH_OBS, generator=g),
        },
        batch_size=[batch, BATCH_F],
    )
    td = _history_td(batch, generator=g)
    td["window"] = window
    td["positive"] = _history_td(batch, generator=g)
    td["negatives"] = _history_td(batch, BATCH_NEG, generator=g)
    td["same_episode"] = _history_td(batch, generator=g)
    td["other_episodes"] = _history_td(batch, BATCH_NEG, generator=g)
    return td


@pytest.fixture(scope="session")
def make_batch() -> Callable[..., TensorDict]:
    """``make_batch(batch=8, seed=0)``: a random batch as the context batch sampler yields it, for obs
    size 3, action size 1, histories of 10 steps, windows of 5 and 7 negatives."""
    return _make_batch


def _small_buffer() -> TensorDictReplayBuffer:
    g = torch.Generator().manual_seed(3)
    trajectories, steps = 8, 40
    n = trajectories * steps
    obs = torch.randn(n, BATCH_OBS, generator=g)
    data = TensorDict(
        {
            keys.OBSERVATION: obs,
            keys.ACTION: torch.rand(n, BATCH_ACT, generator=g),
            ("next", keys.OBSERVATION): obs + 0.1 * torch.randn(n, BATCH_OBS, generator=g),
            keys.TRAJ_IDS: torch.arange(trajectories).repeat_interleave(steps),
            keys.SETTING_ID: (torch.arange(trajectories) // 2).repeat_interleave(steps),
            keys.CONFOUNDERS: torch.randn(n, 2, generator=g),
        },
        batch_size=[n],
    )
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(n))
    buffer.extend(data)
    return buffer


@pytest.fixture(scope="session")
def small_buffer() -> Callable[[], TensorDictReplayBuffer]:
    """``small_buffer()``: a fresh replay buffer of 8 trajectories of 40 steps in 4 settings (2 each),
    obs size 3, action size 1, 2 confounders, the same data on every call."""
    return _small_buffer


def _write_summary(
    path: Path, algo: str, recipe: str, env: str, seed: int, returns, extra=(), budget: str = "paper"
) -> None:
    """A run summary as ``train.py`` writes it: ``returns`` is [(train, test)] per evaluation."""
    history = [
        {
            "scalars": {
                "collect/frames": 100.0 * (i + 1),
                "eval/train/return": train,
                "eval/test/return": test,
                "eval/test/one_step_mse": 0.5,
                "eval/test/multi_step_mse": 2.0,
            },
            "results": [],
        }
        for i, (train, test) in enumerate(returns)
    ]
    overrides = [f"recipe={recipe}", f"env={env}", f"budget={budget}", f"seed={seed}", "logger=csv", *extra]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"algo": algo, "overrides": overrides, "seconds": 60.0, "history": history}))


@pytest.fixture(scope="session")
def write_summary() -> Callable[..., None]:
    """``write_summary(path, algo, recipe, env, seed, returns, extra=(), budget="paper")``: a run
    summary as ``train.py`` writes it, ``returns`` being [(train, test)] per evaluation."""
    return _write_summary


BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _run_benchmark(name: str, argv: Sequence[str] = ()) -> None:
    """Run ``python benchmarks/<name>.py *argv`` in this process (as ``__main__``, with ``sys.argv`` set),
    so that a test sees its ``SystemExit`` and can patch the package functions it calls."""
    script = BENCHMARKS / f"{name}.py"
    saved = sys.argv
    sys.argv = [str(script), *argv]
    try:
        runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv = saved


@pytest.fixture(scope="session")
def run_benchmark() -> Callable[..., None]:
    """``run_benchmark(name, argv)``: the script ``benchmarks/<name>.py`` run with ``argv`` as its
    command line, in this process; a test imports no benchmark script."""
    return _run_benchmark
