"""Checkpoints of a run: written atomically at the end of every iteration, read back by ``resume``.

A checkpoint holds everything a killed run needs to go on as if it had never stopped: the model and
optimizer states (normaliser statistics are buffers of the models), the replay buffer's steps, the
counters, every RNG state, and the evaluation history that the final table is built from.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_DIR = "checkpoints"
LAST = "last.pt"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable or from another kind of run."""


def checkpoint_path(run_dir: str | Path) -> Path:
    """Where a run keeps its latest checkpoint: ``run_dir/checkpoints/last.pt``."""
    return Path(run_dir) / CHECKPOINT_DIR / LAST


def save_checkpoint(run_dir: str | Path, state: dict[str, Any]) -> Path:
    """Writes ``state`` to ``run_dir/checkpoints/last.pt`` atomically (a kill mid-write leaves the
    previous checkpoint intact)."""
    path = checkpoint_path(run_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"format_version": FORMAT_VERSION, **state}, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(run_dir: str | Path) -> dict[str, Any]:
    """Reads ``run_dir``'s latest checkpoint; raises :class:`CheckpointError` naming the path."""
    path = checkpoint_path(run_dir)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}; a run writes one at the end of each iteration")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises several types for truncated or foreign files
        raise CheckpointError(f"cannot read checkpoint {path}: {error}") from error
    if not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION:
        found = state.get("format_version") if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(
            f"checkpoint {path} has format {found!r}; this version reads format {FORMAT_VERSION}"
        )
    return state


def rng_states(*generators: torch.Generator | None) -> dict[str, Any]:
    """The global torch, numpy and python RNG states, plus those of ``generators``."""
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
        "generators": [g.get_state() if g is not None else None for g in generators],
    }


def restore_rng_states(states: dict[str, Any], *generators: torch.Generator | None) -> None:
    """Restores what :func:`rng_states` captured, generators in the same order."""
    torch.set_rng_state(states["torch"])
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])
    for generator, state in zip(generators, states["generators"], strict=True):
        if generator is not None and state is not None:
            generator.set_state(state)
