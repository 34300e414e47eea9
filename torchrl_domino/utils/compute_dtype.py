"""The compute dtype of the planner's rollouts and the update's autocast: ``auto``, ``bfloat16`` or
``float32``, resolved against the device that runs them.

``auto`` (the recipes' default) is bfloat16 only where the device runs it natively (CUDA with bf16; a
CPU with AVX512-BF16 or AMX, confirmed by a timed matmul: :func:`torchrl_domino.utils.machine.bf16_support`),
and float32 everywhere else: on a CPU with AVX2 only, bf16 is emulated and a matmul runs ~55× slower.
An explicit ``bfloat16`` is kept, with one warning line per process where it is emulated.

Every choice says why (:attr:`ComputeDtype.reason`), and the run header, ``train.log`` and
``results.json`` carry it.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import torch

from torchrl_domino.utils.machine import bf16_support

log = logging.getLogger("torchrl_domino")

ALLOWED = ("auto", "float32", "bfloat16", "float16")
_DEVICE_NAMES = {"cpu": "CPU", "cuda": "GPU"}


@dataclass(frozen=True)
class ComputeDtype:
    """A resolved compute dtype.

    Attributes:
        dtype: what the matmuls run in (``torch.float32``, ``torch.bfloat16``, ``torch.float16``).
        requested: what was asked (``"auto"``, ``"bfloat16"``, ...; ``None`` reads as ``"float32"``).
        reason: a phrase for logs, e.g. ``"auto: float32, this CPU has no native bf16"``.
    """

    dtype: torch.dtype
    requested: str
    reason: str

    @property
    def autocast_dtype(self) -> torch.dtype | None:
        """The dtype to autocast to, or ``None`` for float32 (no autocast at all: CPU autocast has no
        float32 mode)."""
        return None if self.dtype == torch.float32 else self.dtype

    @property
    def name(self) -> str:
        return str(self.dtype).removeprefix("torch.")


def _requested_name(value: ComputeDtype | torch.dtype | str | None, name: str) -> str:
    if value is None:
        return "float32"
    if isinstance(value, torch.dtype):
        value = str(value).removeprefix("torch.")
    if value not in ALLOWED:
        raise ValueError(f"{name}={value!r} is not allowed; choose one of {', '.join(ALLOWED)} or null")
    return value


def check_compute_dtype(value: torch.dtype | str | None, name: str = "compute_dtype") -> None:
    """Raises a one-line ``ValueError`` naming ``value`` and the allowed ones; nothing is measured."""
    if not isinstance(value, ComputeDtype):
        _requested_name(value, name)


def _device_name(device: torch.device) -> str:
    return f"this {_DEVICE_NAMES.get(device.type, device.type)}"


@functools.cache
def _warn_emulated(device_type: str, slowdown: float | None) -> None:
    """The one warning line per process and device kind that forcing bf16 without native support gets."""
    measured = "" if slowdown is None else f"; a bf16 matmul measured {slowdown:.0f}x float32's time here"
    log.warning(
        "compute_dtype=bfloat16 on a %s without native bf16: it is emulated%s (compute_dtype=auto picks "
        "float32)",
        _DEVICE_NAMES.get(device_type, device_type),
        measured,
    )


def resolve_compute_dtype(
    value: ComputeDtype | torch.dtype | str | None,
    device: torch.device | str = "cpu",
    name: str = "compute_dtype",
) -> ComputeDtype:
    """``value`` (``"auto"``, ``"bfloat16"``, ``"float32"``, ``"float16"``, a ``torch.dtype`` or ``None``
    for float32) as a :class:`ComputeDtype` for ``device``. An already resolved one is returned as is."""
    if isinstance(value, ComputeDtype):
        return value
    requested = _requested_name(value, name)
    device = torch.device(device)
    where = _device_name(device)
    if requested == "auto":
        support = bf16_support(device)
        if support.native:
            return ComputeDtype(
                torch.bfloat16, "auto", f"auto: bfloat16, {where} has native bf16 ({support.feature})"
            )
        if support.reported:
            slowdown = f"{support.slowdown:.0f}x float32's time"
            why = f"{where} reports {support.feature} but a bf16 matmul measured {slowdown}"
        else:
            why = f"{where} has no native bf16"
        return ComputeDtype(torch.float32, "auto", f"auto: float32, {why}")
    if requested == "bfloat16":
        support = bf16_support(device)
        if not support.native:
            _warn_emulated(device.type, None if support.slowdown is None else round(support.slowdown))
            return ComputeDtype(torch.bfloat16, requested, f"bfloat16 as asked, emulated on {where}")
        return ComputeDtype(torch.bfloat16, requested, "bfloat16 as asked")
    return ComputeDtype(getattr(torch, requested), requested, f"{requested} as asked")


def module_device(module: torch.nn.Module | None) -> torch.device:
    """The device of ``module``'s first parameter or buffer (the CPU without any)."""
    if module is not None:
        for tensor in (*module.parameters(), *module.buffers()):
            return tensor.device
    return torch.device("cpu")
