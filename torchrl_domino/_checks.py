"""Argument checks shared by constructors, so every part words its one-line errors the same way."""

from __future__ import annotations

import torch


def check_positive_ints(prefix: str = "", **values: object) -> None:
    """Raises ``ValueError("<prefix><name>=<value> must be a positive int")`` for the first bad value.

    ``bool`` is refused too: ``True`` is an ``int`` to Python but never a count a user meant.

    Example:
        >>> check_positive_ints("algo.", epochs=8, minibatches=0)
        Traceback (most recent call last):
        ...
        ValueError: algo.minibatches=0 must be a positive int
    """
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{prefix}{name}={value!r} must be a positive int")


def as_compute_dtype(dtype: torch.dtype | str | None, name: str = "compute_dtype") -> torch.dtype | None:
    """``torch.bfloat16`` or its name ``"bfloat16"`` (what a YAML recipe can say); ``None`` stays ``None``."""
    if dtype is None or isinstance(dtype, torch.dtype):
        return dtype
    allowed = ("float32", "bfloat16", "float16")
    if dtype not in allowed:
        raise ValueError(f"{name}={dtype!r} is not allowed; choose one of {', '.join(allowed)} or null")
    return getattr(torch, dtype)
