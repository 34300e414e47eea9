"""Array-type dispatch for reward functions that accept numpy arrays and torch tensors alike.

``domino_envs`` must not import torch, so we look the torch module up only when the caller has
already passed a tensor (which means torch is imported). Both libraries share the method names we
need (``.sum``, ``.clip``, ``.all``) and the functions ``cos``, ``arctan2``, ``isfinite``, ``where``.
"""

from __future__ import annotations

import sys
from types import ModuleType
from typing import Any

import numpy as np


def namespace(x: Any) -> ModuleType:
    """numpy for numpy arrays and scalars, torch for torch tensors."""
    if type(x).__module__.startswith("torch"):
        return sys.modules["torch"]
    return np


def square_norm(x: Any) -> Any:
    """Sum of squares over the last axis: ``[..., d] -> [...]``."""
    return (x * x).sum(-1)


def indicator(condition: Any, like: Any) -> Any:
    """1.0 where ``condition`` holds, else 0.0, in the floating dtype of ``like``."""
    xp = namespace(like)
    one = like[..., 0] * 0 + 1
    return xp.where(condition, one, one * 0)
