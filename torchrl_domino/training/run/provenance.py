"""Where a result came from: the source commit a run was made with, recorded in its ``results.json``.

The entry point reads it when training starts (or resumes), so that edits to the checkout during a long
run do not leave the end's commit on a result the start's code produced."""

from __future__ import annotations

import subprocess
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[2]


def source_commit() -> str | None:
    """The git commit of the checkout this package runs from, ``+dirty`` when it has uncommitted changes
    to tracked files; ``None`` outside a git checkout (an installed wheel)."""
    try:
        commit = _git("rev-parse", "HEAD")
        dirty = _git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.CalledProcessError):
        return None
    return commit + ("+dirty" if dirty else "")


def _git(*args: str) -> str:
    done = subprocess.run(
        ["git", *args], cwd=PACKAGE_DIR, capture_output=True, text=True, check=True, timeout=10
    )
    return done.stdout.strip()
