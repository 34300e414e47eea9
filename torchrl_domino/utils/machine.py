"""What machine a figure came from, and whether it runs bfloat16 natively.

The machines this project runs on are not one CPU generation: some have AVX-512 with native bf16
instructions (AVX512-BF16 or AMX), others AVX2 only, where torch emulates a bf16 matmul about 55× slower
than float32. So every timing carries the machine it came from (:func:`machine_info` into
``results.json``, :func:`machine_header` atop every benchmark), and ``compute_dtype=auto``
(:mod:`torchrl_domino.utils.compute_dtype`) asks :func:`bf16_support` whether bf16 pays here.

:func:`bf16_support` trusts no flag alone: the CPU's flags say what the silicon has, not what torch's
kernels use (``ONEDNN_MAX_CPU_ISA`` or a hypervisor can hide it), so a yes is confirmed by timing one
bf16 matmul against float32 (tens of milliseconds, once per process and device).
"""

from __future__ import annotations

import functools
import os
import platform
import time
from dataclasses import dataclass
from typing import Any

import torch

# A bf16 matmul slower than this multiple of float32's is emulated, not native (native: 0.3-1.2×; an
# AVX2 CPU's emulation: ~55×).
NATIVE_BF16_MAX_SLOWDOWN = 2.0
_PROBE_SHAPE = (256, 256)  # [rows, features]: a few hundred µs in float32 on one core
_PROBE_REPEATS = 10
_CLEAR_AFTER, _CLEARLY_EMULATED = 3, 4 * NATIVE_BF16_MAX_SLOWDOWN


@dataclass(frozen=True)
class BF16Support:
    """Whether ``device`` runs bfloat16 natively, and what was seen to decide it.

    Attributes:
        native: the hardware reports bf16 instructions *and* a bf16 matmul ran at most
            ``NATIVE_BF16_MAX_SLOWDOWN`` × float32's time.
        reported: what the capability flags say (CPU: AVX512-BF16 or AMX; CUDA: compute capability).
        slowdown: a bf16 matmul's time over float32's (``None`` where it was not timed).
        feature: the flag behind ``reported`` (``"AVX512_BF16"``, ``"AMX"``, ``"cuda"``) or ``None``.
    """

    native: bool
    reported: bool
    slowdown: float | None
    feature: str | None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; elsewhere ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def _cpu_bf16_feature() -> str | None:
    # torch's own checks (cpuinfo), private but stable since 2.1; a torch without them reports none.
    checks = (("AMX", "_is_amx_tile_supported"), ("AVX512_BF16", "_is_avx512_bf16_supported"))
    for feature, name in checks:
        check = getattr(torch.cpu, name, None)
        if check is not None and check():
            return feature
    return None


def bf16_matmul_slowdown(device: torch.device | str = "cpu", repeats: int = _PROBE_REPEATS) -> float:
    """A ``[256, 256] × [256, 256]`` matmul's best time in bfloat16 over float32's on ``device``.

    The two are timed interleaved, ``repeats`` times each after a warm-up round (oneDNN builds its
    kernel on the first call), and the best of each is kept: a busy machine (two runs side by side)
    delays some repeats, rarely all of them. Measured: 14 ms where bf16 is native; where it is emulated the
    probe stops after 3 rounds that leave no doubt (~90 ms, warm-up included).
    """
    device = torch.device(device)
    gen = torch.Generator().manual_seed(0)
    a32 = torch.randn(*_PROBE_SHAPE, generator=gen).to(device)
    b32 = torch.randn(_PROBE_SHAPE[1], _PROBE_SHAPE[1], generator=gen).to(device)
    operands = {torch.float32: (a32, b32), torch.bfloat16: (a32.bfloat16(), b32.bfloat16())}
    best = dict.fromkeys(operands, float("inf"))
    for repeat in range(repeats + 1):
        for dtype, (a, b) in operands.items():
            start = time.perf_counter()
            torch.mm(a, b)
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            if repeat:  # round 0 is the warm-up
                best[dtype] = min(best[dtype], time.perf_counter() - start)
        if repeat >= _CLEAR_AFTER and best[torch.bfloat16] > _CLEARLY_EMULATED * best[torch.float32]:
            break  # emulated beyond doubt (load only ever slows a repeat): no need to wait for more
    return best[torch.bfloat16] / best[torch.float32]


@functools.cache
def _bf16_support(device_type: str, index: int | None) -> BF16Support:
    device = torch.device(device_type, index) if index is not None else torch.device(device_type)
    if device.type == "cpu":
        feature = _cpu_bf16_feature()
    elif device.type == "cuda":
        feature = "cuda" if torch.cuda.is_bf16_supported(including_emulation=False) else None
    else:  # mps, xpu, ...: no check we trust; float32 is never wrong
        return BF16Support(native=False, reported=False, slowdown=None, feature=None)
    slowdown = bf16_matmul_slowdown(device)
    native = feature is not None and slowdown <= NATIVE_BF16_MAX_SLOWDOWN
    return BF16Support(native=native, reported=feature is not None, slowdown=slowdown, feature=feature)


def bf16_support(device: torch.device | str = "cpu") -> BF16Support:
    """Whether ``device`` runs bfloat16 natively (flags confirmed by a timed matmul; cached per process)."""
    device = torch.device(device)
    return _bf16_support(device.type, device.index)


def gpu_name() -> str | None:
    """The first CUDA device's name, or ``None`` without one."""
    return torch.cuda.get_device_name(0) if torch.cuda.is_available() else None


def machine_info() -> dict[str, Any]:
    """The machine a run or a benchmark ran on: what ``results.json`` records as ``"machine"``.

    Keys: ``cpu_model``, ``cpu_capability`` (torch's kernel level: ``AVX2``, ``AVX512``, ...),
    ``native_bf16`` (of the CPU, :func:`bf16_support`), ``bf16_slowdown`` (its measured matmul ratio),
    ``torch_threads``, ``cores``, ``gpu`` (``None`` without one), ``torch``.
    """
    support = bf16_support("cpu")
    return {
        "cpu_model": cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "native_bf16": support.native,
        "bf16_slowdown": None if support.slowdown is None else round(support.slowdown, 2),
        "torch_threads": torch.get_num_threads(),
        "cores": os.cpu_count(),
        "gpu": gpu_name(),
        "torch": torch.__version__,
    }


def machine_label(info: dict[str, Any]) -> str:
    """A short name of a machine for a table cell: ``AMD EPYC, AVX512+bf16`` or ``AMD EPYC, AVX2``
    (the GPU's name instead where there is one). The CPU model alone does not tell the machines here
    apart: one EPYC model name covers both the AVX2 and the AVX-512 kind."""
    if info.get("gpu"):
        return str(info["gpu"])
    bf16 = "+bf16" if info.get("native_bf16") else ""
    return f"{info.get('cpu_model', 'unknown CPU')}, {info.get('cpu_capability', '?')}{bf16}"


def machine_header(info: dict[str, Any] | None = None) -> str:
    """The one line every benchmark prints first, e.g. ``machine: AMD EPYC | torch AVX2 | native bf16:
    no (a bf16 matmul 55.1x float32) | 2 torch threads of 2 cores | no GPU | torch 2.13.0``."""
    info = machine_info() if info is None else info
    slowdown = info.get("bf16_slowdown")
    timed = "" if slowdown is None else f" (a bf16 matmul {slowdown:.2f}x float32)"
    return (
        f"machine: {info['cpu_model']} | torch {info['cpu_capability']} | "
        f"native bf16: {'yes' if info['native_bf16'] else 'no'}{timed} | "
        f"{info['torch_threads']} torch threads of {info['cores']} cores | "
        f"{'GPU ' + info['gpu'] if info.get('gpu') else 'no GPU'} | torch {info['torch']}"
    )
