"""``compute_dtype: auto`` and the machine record: bf16 only where it is native, one warning where it is
forced without, and the machine beside every figure (results.json, benchmark headers, the report)."""

import json
import logging

import pytest
import torch
from tensordict import TensorDict

from torchrl_domino.modules import ContextualDynamics
from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.reporting.report import find_runs, report
from torchrl_domino.utils import compute_dtype, machine
from torchrl_domino.utils.compute_dtype import ComputeDtype, check_compute_dtype, resolve_compute_dtype
from torchrl_domino.utils.machine import (
    BF16Support,
    bf16_support,
    machine_header,
    machine_info,
    machine_label,
)

NATIVE = BF16Support(native=True, reported=True, slowdown=0.6, feature="AVX512_BF16")
EMULATED = BF16Support(native=False, reported=False, slowdown=55.0, feature=None)


@pytest.fixture
def cpu_support(monkeypatch):
    """Sets what :func:`bf16_support` answers for the CPU; the once-per-process caches start empty."""

    def set_support(support: BF16Support) -> None:
        monkeypatch.setattr(compute_dtype, "bf16_support", lambda device="cpu": support)

    compute_dtype._warn_emulated.cache_clear()
    yield set_support
    compute_dtype._warn_emulated.cache_clear()


def test_auto_picks_float32_without_native_bf16_and_bfloat16_with_it(cpu_support):
    cpu_support(EMULATED)
    choice = resolve_compute_dtype("auto")
    assert choice.dtype == torch.float32 and choice.autocast_dtype is None
    assert choice.reason == "auto: float32, this CPU has no native bf16"
    cpu_support(NATIVE)
    choice = resolve_compute_dtype("auto")
    assert choice.dtype == torch.bfloat16 and choice.autocast_dtype == torch.bfloat16
    assert choice.reason == "auto: bfloat16, this CPU has native bf16 (AVX512_BF16)"


def test_auto_trusts_the_timed_matmul_over_the_flags(monkeypatch):
    # the flags say AVX512-BF16, but torch's kernels emulate it (a capped oneDNN ISA, a hypervisor)
    monkeypatch.setattr(machine, "_cpu_bf16_feature", lambda: "AVX512_BF16")
    monkeypatch.setattr(machine, "bf16_matmul_slowdown", lambda device: 30.0)
    machine._bf16_support.cache_clear()
    try:
        support = bf16_support("cpu")
        assert (support.native, support.reported, support.slowdown) == (False, True, 30.0)
        assert resolve_compute_dtype("auto").reason == (
            "auto: float32, this CPU reports AVX512_BF16 but a bf16 matmul measured 30x float32's time"
        )
        monkeypatch.setattr(machine, "bf16_matmul_slowdown", lambda device: 0.7)
        machine._bf16_support.cache_clear()
        assert bf16_support("cpu").native and resolve_compute_dtype("auto").dtype == torch.bfloat16
    finally:
        machine._bf16_support.cache_clear()  # the real machine's answer for every later test


def test_explicit_choices_are_kept_and_bad_names_are_one_line_errors(cpu_support):
    cpu_support(NATIVE)
    assert resolve_compute_dtype(None).dtype == torch.float32
    assert resolve_compute_dtype("float32").reason == "float32 as asked"
    assert resolve_compute_dtype(torch.bfloat16).dtype == torch.bfloat16
    resolved = resolve_compute_dtype("auto")
    assert resolve_compute_dtype(resolved) is resolved
    with pytest.raises(
        ValueError, match=r"^planner.compute_dtype='float8' is not allowed; choose one of auto,"
    ):
        check_compute_dtype("float8", "planner.compute_dtype")


def test_forcing_bf16_without_native_support_warns_once_and_still_plans(cpu_support, caplog):
    cpu_support(EMULATED)
    dynamics = ContextualDynamics(
        3, 1, context_size=0, context_mode="none", num_heads=2, hidden_size=8, depth=2
    )
    low, high = -torch.ones(1), torch.ones(1)

    def reward_fn(obs, action, next_obs):
        return -next_obs.pow(2).sum(-1)

    with caplog.at_level(logging.WARNING, logger="torchrl_domino"):
        planners = [
            ContextCEMPlanner(
                dynamics,
                reward_fn,
                low,
                high,
                horizon=2,
                population=8,
                num_elites=2,
                iterations=1,
                compute_dtype="bfloat16",
            )
            for _ in range(2)
        ]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == [
        "compute_dtype=bfloat16 on a CPU without native bf16: it is emulated; a bf16 matmul measured 55x "
        "float32's time here (compute_dtype=auto picks float32)"
    ]
    assert planners[0].compute_choice == ComputeDtype(
        torch.bfloat16, "bfloat16", "bfloat16 as asked, emulated on this CPU"
    )
    td = TensorDict(
        {
            "observation": torch.zeros(2, 3),
            "history": torch.zeros(2, 4, 7),
            "history_mask": torch.zeros(2, 4, dtype=torch.bool),
        },
        batch_size=[2],
    )
    action = planners[0](td)["action"]
    assert action.shape == (2, 1) and action.dtype == torch.float32 and bool(torch.isfinite(action).all())


def test_the_machine_record_names_the_cpu_its_kernels_and_bf16():
    info = machine_info()
    assert set(info) == {
        "cpu_model",
        "cpu_capability",
        "native_bf16",
        "bf16_slowdown",
        "torch_threads",
        "cores",
        "gpu",
        "torch",
    }
    assert info["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["torch_threads"] == torch.get_num_threads() and isinstance(info["native_bf16"], bool)
    header = machine_header(info)
    assert header.startswith(f"machine: {info['cpu_model']} | torch {info['cpu_capability']} | native bf16: ")
    assert "\n" not in header
    assert (
        machine_label(
            {**info, "gpu": None, "cpu_model": "AMD EPYC", "cpu_capability": "AVX2", "native_bf16": False}
        )
        == "AMD EPYC, AVX2"
    )
    assert machine_label({**info, "gpu": "NVIDIA H100"}) == "NVIDIA H100"


def _summary(path, seed, machine_record, seconds):
    history = [
        {
            "scalars": {
                "collect/frames": 100.0,
                "eval/train/return": -1.0,
                "eval/test/return": -2.0,
                "eval/test/one_step_mse": 0.5,
                "eval/test/multi_step_mse": 2.0,
            },
            "results": [],
        }
    ]
    summary = {
        "algo": "mb",
        "overrides": ["recipe=mb_domino", "env=pendulum_m_l", "budget=cpu", f"seed={seed}"],
        "seconds": seconds,
        "history": history,
    }
    if machine_record is not None:
        summary["machine"] = machine_record
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary))


def test_the_report_marks_a_table_that_mixes_machines(tmp_path):
    avx2 = {"cpu_model": "AMD EPYC", "cpu_capability": "AVX2", "native_bf16": False, "gpu": None}
    avx512 = {"cpu_model": "AMD EPYC", "cpu_capability": "AVX512", "native_bf16": True, "gpu": None}
    _summary(tmp_path / "one" / "seed0.json", 0, avx2, 100.0)
    assert "machine" not in report(find_runs([tmp_path / "one"]))  # one machine: the table as before
    _summary(tmp_path / "one" / "seed1.json", 1, avx512, 300.0)
    lines = report(find_runs([tmp_path / "one"])).splitlines()
    assert lines[0].endswith("| s/run | machine |")
    assert lines[2].endswith("| 200 † | AMD EPYC, AVX2; AMD EPYC, AVX512+bf16 |")
    assert lines[-1] == (
        "Runs from more than one machine: compare s/run only within one machine; † averages runs from "
        "different machines."
    )
    _summary(tmp_path / "old" / "seed0.json", 0, None, 100.0)  # written before runs recorded a machine
    _summary(tmp_path / "old" / "seed1.json", 1, None, 100.0)
    assert "machine" not in report(find_runs([tmp_path / "old"]))
