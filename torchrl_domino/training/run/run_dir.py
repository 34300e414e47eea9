"""A run directory belongs to one run: a new run refuses a directory an earlier run wrote, unless asked.

Hydra writes ``.hydra/`` into ``hydra.run.dir`` before the task starts, so reusing the directory of an
earlier run would replace that run's saved overrides (what ``resume=`` reads) and then its checkpoint,
results and logs. The check runs before Hydra does; ``overwrite=true`` removes the earlier run's files
first (only the files a run writes, nothing else in the directory).

A run also holds an exclusive advisory lock (``fcntl.flock``) on ``<run_dir>/.lock`` for its whole life
(:func:`lock_run_dir`), so a second run started into a live run's directory is refused. The kernel drops
the lock when the process ends, however it ends, so a killed run leaves nothing stuck: the file stays,
unlocked, and the next run takes it. The lock file is not one of ``RUN_FILES``: it does not make a
directory "hold a run", and ``overwrite=true`` never removes it (removing a lock file while a process
holds it would let two runs lock two different files). Where ``fcntl`` does not exist (Windows) runs are
not locked.
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

try:
    import fcntl
except ImportError:  # Windows: no advisory file locks; runs go unlocked there
    fcntl = None  # type: ignore[assignment]

from torchrl_domino.training.run.checkpoint import CHECKPOINT_DIR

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
    "analysis",  # python -m torchrl_domino.analysis.analyze's figures
)


class RunDirError(ValueError):
    """``hydra.run.dir`` names the directory of an earlier run."""


# The advisory lock a live run holds (see the module docstring); deliberately not in RUN_FILES.
LOCK_FILE = ".lock"


class RunDirInUseError(RunDirError):
    """Another live process holds the run directory's lock."""


def _holder(fd: int) -> str:
    """The pid the lock's holder wrote into the lock file, or ``unknown``."""
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        text = ""
    return text if text.isdigit() else "unknown"


def _in_use(run_dir: Path, fd: int) -> RunDirInUseError:
    return RunDirInUseError(
        f"{run_dir} is in use by a live run (pid {_holder(fd)}); wait for it, or pick another directory"
    )


class RunLock:
    """The exclusive lock of one run directory, held from :meth:`acquire` until :meth:`release`.

    It is a ``fcntl.flock`` on ``<run_dir>/.lock``, which holds the holder's pid (for the error
    message). Use it as a context manager, or acquire and release it around the run.
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock now."""
        return self._fd is not None

    def acquire(self) -> RunLock:
        """Takes the lock without waiting; raises :class:`RunDirInUseError` when a live run holds it."""
        if fcntl is None or self._fd is not None:
            return self
        self.run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)  # not inherited by exec'd children
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            error = _in_use(self.run_dir, fd)
            os.close(fd)
            raise error from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self._fd = fd
        return self

    def release(self, remove: bool = False) -> None:
        """Drops the lock (the file stays; the next run locks it again). Safe to call twice.

        ``remove``: also delete the lock file, while still holding it (so no other run can hold the
        file being deleted), and the run directory if nothing else is left in it: what a run that
        never started does (:func:`discard_unstarted_run`).
        """
        fd, self._fd = self._fd, None
        if remove:
            self.path.unlink(missing_ok=True)
        if fd is not None:
            os.close(fd)  # closing the only descriptor releases the flock
        if remove and self.run_dir.is_dir() and not any(self.run_dir.iterdir()):
            self.run_dir.rmdir()

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.release()


def lock_run_dir(run_dir: str | Path) -> RunLock:
    """The held lock of ``run_dir`` (see :class:`RunLock`); raises :class:`RunDirInUseError` with a
    one-line message naming the directory and the live run's pid when another process holds it."""
    return RunLock(run_dir).acquire()


def check_not_in_use(run_dir: str | Path) -> None:
    """Raises :class:`RunDirInUseError` when a live run holds ``run_dir``'s lock; creates nothing.

    Used before Hydra starts (which would write ``.hydra/`` into the directory), so a second run into a
    live run's directory touches none of its files.
    """
    if fcntl is None:
        return
    run_dir = Path(run_dir)
    try:
        fd = os.open(run_dir / LOCK_FILE, os.O_RDONLY)
    except OSError:  # no lock file (or no directory): no run has started there
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _in_use(run_dir, fd) from None
    finally:
        os.close(fd)  # also drops the shared lock just taken


# What Hydra has already written for the run now starting, once the task runs.
HYDRA_FILES = (".hydra", "train.log")


def earlier_run_files(run_dir: Path, ignore: Sequence[str] = ()) -> list[str]:
    """The files and folders of an earlier run in ``run_dir`` (empty when it holds none)."""
    return [name for name in RUN_FILES if name not in ignore and (run_dir / name).exists()]


def discard_unstarted_run(run_dir: Path, lock: RunLock, keep: Sequence[str] = ()) -> None:
    """Removes what a run that failed before its first step wrote into ``run_dir``: Hydra's
    ``.hydra/`` and ``train.log``, the loggers' folders, the lock file and the directory itself if it
    is then empty, so that fixing the input and rerunning the same command just works.

    ``keep``: run files that were there before this run started (never removed). Any offline wandb run
    the failed build started is finished first, so its service writes nothing into a removed folder.
    """
    wandb = sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish()
    _remove(run_dir, earlier_run_files(run_dir, ignore=keep))
    lock.release(remove=True)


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
    _remove(run_dir, found)


def _remove(run_dir: Path, names: Sequence[str]) -> None:
    """Deletes the files and folders ``names`` of ``run_dir``."""
    for name in names:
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
