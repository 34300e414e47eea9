"""A run directory belongs to one run: a new run refuses a directory an earlier run wrote, unless asked.

Hydra writes ``.hydra/`` into ``hydra.run.dir`` before the task starts, so reusing the directory of an
earlier run would replace that run's saved overrides (what ``resume=`` reads) and then its checkpoint,
results and logs. The check runs before Hydra does; ``overwrite=true`` removes the earlier run's files
first (only the files a run writes, nothing else in the directory).
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path

from torchrl_domino.training.checkpoint import CHECKPOINT_DIR

WANDB_RUN_ID_FILE = "wandb_run_id"
# Everything a run writes into its directory: Hydra's config and log, ours, the loggers'.
RUN_FILES = (
    ".hydra",
    "train.log",
    CHECKPOINT_DIR,
    "results.json",
    "table.txt",
    "csv",
    "wandb",
    WANDB_RUN_ID_FILE,
    "analysis",  # python -m torchrl_domino.analyze's figures
)


class RunDirError(ValueError):
    """``hydra.run.dir`` names the directory of an earlier run."""


# What Hydra has already written for the run now starting, once the task runs.
HYDRA_FILES = (".hydra", "train.log")


def earlier_run_files(run_dir: Path, ignore: Sequence[str] = ()) -> list[str]:
    """The files and folders of an earlier run in ``run_dir`` (empty when it holds none)."""
    return [name for name in RUN_FILES if name not in ignore and (run_dir / name).exists()]


def explicit_run_dir(overrides: Sequence[str]) -> Path | None:
    """The directory a ``hydra.run.dir=`` override names (the last one wins), else ``None``."""
    values = [o.split("=", 1)[1] for o in overrides if o.startswith("hydra.run.dir=")]
    return Path(values[-1]).expanduser().resolve() if values else None


def claim_run_dir(run_dir: Path, overwrite: bool, ignore: Sequence[str] = ()) -> None:
    """Refuses ``run_dir`` when an earlier run wrote it, or clears that run's files if ``overwrite``.

    ``ignore``: files that belong to the run now starting (``HYDRA_FILES`` once Hydra has started it),
    neither counted nor removed. Raises :class:`RunDirError` with a one-line message naming the
    directory and the ways out.
    """
    found = earlier_run_files(run_dir, ignore)
    if not found:
        return
    if not overwrite:
        raise RunDirError(
            f"hydra.run.dir={run_dir} already holds a run ({', '.join(found)}); continue it with "
            f"resume={run_dir}, pick another directory, or pass overwrite=true to replace it"
        )
    for name in found:
        path = run_dir / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()


def multirun_subdir(overrides: Sequence[str], exclude_keys: Sequence[str]) -> str:
    """The directory name a multirun gives the run of these overrides (``hydra.job.override_dirname``).

    Hydra computes it inside the launcher; scripts that prepare a sweep's directories (to seed them with
    committed summaries) need the same name before the sweep starts. Hydra's own function is private
    (``hydra._internal``), and its rule is this: the overrides, without ``exclude_keys``, sorted, joined by
    commas.
    """
    kept = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") not in exclude_keys]
    return ",".join(sorted(kept))
