"""Checkpoints of a run: written atomically at the end of every iteration, read back by ``resume``.

A checkpoint holds everything a killed run needs to go on as if it had never stopped: the model and
optimizer states (normaliser statistics are buffers of the models), the replay buffer's steps, the
counters, every RNG state, and the evaluation history that the final table is built from.
It is made of plain containers, tensors, tensordicts and numpy arrays, never an object of a class of this
package (the counters are saved as their ``__dict__``), so ``torch.load`` imports no module of ours and a
module that moves breaks no old checkpoint (the smoke tests of every trainer check the pickle).
"""

from __future__ import annotations

import os
import random
import zipfile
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
    """Writes ``state`` to ``run_dir/checkpoints/last.pt`` atomically.

    The new checkpoint goes to a temporary file in the same directory, is flushed and fsync'd, and only
    then renamed over ``last.pt`` (then the directory is fsync'd, so the rename survives a power cut).
    A kill or an error mid-write leaves the previous checkpoint intact; a failed write removes its
    temporary file.
    """
    path = checkpoint_path(run_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    try:
        with open(tmp, "wb") as file:
            torch.save({"format_version": FORMAT_VERSION, **state}, file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def _fsync_dir(directory: Path) -> None:
    """Makes a rename in ``directory`` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # Windows cannot open a directory
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _short_reason(error: BaseException, limit: int = 160) -> str:
    """The first line of ``error`` (torch's messages can run to many lines), at most ``limit`` chars."""
    lines = str(error).strip().splitlines()
    reason = lines[0].strip() if lines else ""
    reason = f"{type(error).__name__}: {reason}" if reason else type(error).__name__
    return reason if len(reason) <= limit else reason[: limit - 3] + "..."


def unreadable(path: Path, error: BaseException) -> CheckpointError:
    """The one-line error for a checkpoint that cannot be read (truncated, corrupt, not a checkpoint)."""
    return CheckpointError(
        f"checkpoint {path} is unreadable (truncated or corrupt: {_short_reason(error)}); "
        "restore it from a copy, or start the run over with overwrite=true"
    )


def check_readable(path: str | Path) -> None:
    """A cheap test that ``path`` is a whole checkpoint file, without loading it.

    ``torch.save`` writes a zip archive whose directory sits at the end, so a truncated file has none.
    This catches truncation before a run starts; :func:`load_checkpoint` catches the rest.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            if not archive.namelist():
                raise zipfile.BadZipFile("empty archive")
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as error:
        raise unreadable(path, error) from None


def load_checkpoint(run_dir: str | Path) -> dict[str, Any]:
    """Reads ``run_dir``'s latest checkpoint.

    Raises :class:`CheckpointError` with a one-line message naming the path when the file is missing,
    truncated or corrupt, or from another format version.
    """
    path = checkpoint_path(run_dir)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}; a run writes one at the end of each iteration")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises several types for truncated or foreign files
        raise unreadable(path, error) from error
    if not isinstance(state, dict) or state.get("format_version") != FORMAT_VERSION:
        found = state.get("format_version") if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(
            f"checkpoint {path} has format {found!r}; this version reads format {FORMAT_VERSION}"
        )
    return state


def seed_global_rngs(seed: int) -> None:
    """Seeds the global torch, numpy and python RNGs, the ones :func:`rng_states` saves.

    Our own draws use dedicated generators or torch's global one; numpy's and python's are seeded too so
    that a library or a user's module drawing from them repeats with the run's seed as well.
    """
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)  # numpy takes 32-bit seeds only
    random.seed(seed)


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
