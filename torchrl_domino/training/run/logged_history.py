"""Logging a run's scalar history exactly once, across kills and resumes.

A run appends one entry per evaluation to its history, checkpoints, then logs. A kill between the
checkpoint and the logging would lose those scalars; a marker file written after logging says how many
entries reached the loggers, and the next call (on resume) logs the rest. A kill *during* the logging
leaves some of an entry's rows in the CSV files but no marker for them, so before logging the rest, the
CSV rows at or after the first unlogged step are dropped: each step ends up in the CSV exactly once.
The marker itself is replaced atomically, so a kill never leaves it half written.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from torchrl_domino.training.run.checkpoint import CHECKPOINT_DIR
from torchrl_domino.training.run.logger import RunLogger

MARKER = "logged_entries"


def _entry_step(history: Sequence[dict[str, Any]], index: int, step_key: str | None) -> int:
    return index if step_key is None else int(history[index][step_key])


def log_pending(
    run_dir: str | Path,
    logger: RunLogger | None,
    history: Sequence[dict[str, Any]],
    step_key: str | None = None,
) -> None:
    """Logs ``history[i]["scalars"]`` for the entries not logged yet, at step ``i`` (or at
    ``history[i][step_key]``), then records how many entries are logged."""
    marker = Path(run_dir) / CHECKPOINT_DIR / MARKER
    logged = int(marker.read_text()) if marker.is_file() else 0
    if logger is not None and logged < len(history):
        logger.discard_csv_from(_entry_step(history, logged, step_key))
        for index in range(logged, len(history)):
            logger.log(history[index]["scalars"], step=_entry_step(history, index, step_key))
    marker.parent.mkdir(parents=True, exist_ok=True)
    partial = marker.with_suffix(".tmp")
    partial.write_text(str(len(history)))
    os.replace(partial, marker)  # a kill mid-write (CI saw an empty marker) leaves the old one
