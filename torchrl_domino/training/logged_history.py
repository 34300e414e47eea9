"""Logging a run's scalar history exactly once, across kills and resumes.

A run appends one entry per evaluation to its history, checkpoints, then logs. A kill between the
checkpoint and the logging would lose those scalars; a marker file written after logging says how many
entries reached the loggers, and the next call (on resume) logs the rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from torchrl_domino.training.checkpoint import CHECKPOINT_DIR
from torchrl_domino.training.run_logger import RunLogger

MARKER = "logged_entries"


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
    if logger is not None:
        for index in range(logged, len(history)):
            step = index if step_key is None else int(history[index][step_key])
            logger.log(history[index]["scalars"], step=step)
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(str(len(history)))
