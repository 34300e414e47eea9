"""Scalars of a run, to wandb (offline) and CSV, both inside the run directory.

TorchRL's :class:`~torchrl.record.loggers.WandbLogger` and :class:`~torchrl.record.loggers.CSVLogger` do
the writing. This wrapper adds what they leave to the caller: wandb runs offline without ever touching
the network, its environment variables don't leak into the rest of the process (``WandbLogger`` sets
``WANDB_MODE`` in ``os.environ`` and never unsets it), and one call logs to every backend.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import CSVLogger, Logger, WandbLogger

from torchrl_domino.training.run.run_dir import WANDB_RUN_ID_FILE


@contextmanager
def _preserved_environment() -> Iterator[None]:
    """Restores ``os.environ`` exactly as it was, whatever the block sets or deletes."""
    saved = dict(os.environ)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def _keep_rows_before(path: Path, step: int) -> None:
    """Rewrites a ``step,value`` CSV file with only its complete rows whose step is below ``step``."""
    kept = []
    for line in path.read_text().splitlines(keepends=True):
        row = line.rstrip("\n").split(",")
        if line.endswith("\n") and len(row) == 2 and row[0].lstrip("-").isdigit() and int(row[0]) < step:
            kept.append(line)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(kept))
    tmp.replace(path)


class RunLogger:
    """Logs the same scalars to wandb (offline by default) and/or CSV under ``run_dir``.

    Layout: ``run_dir/wandb/offline-run-*`` (upload later with ``wandb sync run_dir/wandb/offline-run-*``)
    and ``run_dir/csv/scalars/<key>.csv`` (one ``step,value`` file per key).

    Args:
        run_dir: the run directory (Hydra's ``hydra.run.dir``).
        exp_name: the run's name in wandb and the CSV folder name.
        wandb: log to wandb.
        csv: log to CSV files.
        offline: wandb mode; ``True`` never needs a network. ``False`` needs a wandb login.
        project: the wandb project.
        run_id: the wandb run id; a resumed run passes its first id so ``wandb sync`` merges the two.
        config: the resolved config, stored with the wandb run.
    """

    def __init__(
        self,
        run_dir: str | Path,
        exp_name: str = "domino",
        wandb: bool = True,
        csv: bool = True,
        offline: bool = True,
        project: str = "torchrl_domino",
        run_id: str | None = None,
        config: Mapping | None = None,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.loggers: list[Logger] = []
        self.wandb_run_id: str | None = None
        self._has_logged = False  # rows this process wrote are never torn: only a fresh logger cleans up
        if csv:
            self.loggers.append(CSVLogger(exp_name="csv", log_dir=str(self.run_dir)))
        if wandb:
            self.loggers.append(self._make_wandb(exp_name, offline, project, run_id, config))

    def _make_wandb(
        self, exp_name: str, offline: bool, project: str, run_id: str | None, config: Mapping | None
    ) -> WandbLogger:
        with _preserved_environment():
            # wandb reads WANDB_* variables; these two keep it local and quiet for this run only.
            os.environ["WANDB_SILENT"] = "true"
            os.environ["WANDB_CONSOLE"] = "off"  # no stdout capture: tqdm and the table stay intact
            logger = WandbLogger(
                exp_name=exp_name,
                offline=offline,
                save_dir=str(self.run_dir),
                id=run_id,
                project=project,
                config=dict(config or {}),
                resume="allow" if run_id else None,
                log_env_packages=False,
            )
        self.wandb_run_id = logger.experiment.id
        return logger

    def log(self, metrics: Mapping[str, float], step: int) -> None:
        """Logs every scalar of ``metrics`` at ``step`` to every backend."""
        self._has_logged = True
        for logger in self.loggers:
            for name, value in metrics.items():
                logger.log_scalar(name, float(value), step=step)

    def log_images(self, images: Mapping[str, str | Path], step: int) -> None:
        """Logs image files (PNG) at ``step`` to wandb, each under its key (``analysis/contexts_pca``);
        the CSV backend has no images and skips them."""
        for logger in self.loggers:
            if isinstance(logger, WandbLogger):
                import wandb  # here, not at the top: a csv-only run never loads wandb

                with _preserved_environment():
                    media = {name: wandb.Image(str(path)) for name, path in images.items()}
                    logger.experiment.log(media, step=step)

    def discard_csv_from(self, step: int) -> None:
        """Drops the CSV rows at ``step`` or later, and any torn last line, from every scalar file.

        A run killed while logging leaves part of an iteration's rows behind; the resumed run logs the
        whole iteration again, so without this the CSV would hold those steps twice. Rows already in a
        wandb offline file cannot be taken back; there the re-logged step repeats the same values.
        """
        if self._has_logged:  # every iteration after the first: nothing of an earlier process to drop
            return
        for logger in self.loggers:
            if isinstance(logger, CSVLogger):
                experiment = logger.experiment
                for handle in experiment.files.values():  # reopened on the next write, after the rewrite
                    handle.close()
                experiment.files.clear()
                for path in (Path(experiment.log_dir) / "scalars").rglob("*.csv"):
                    _keep_rows_before(path, step)

    def close(self, wait_for_files: bool = False) -> None:
        """Finishes the wandb run.

        Args:
            wait_for_files: also shut down the process's wandb service, which returns only once the
                offline ``.wandb`` file is written to disk. ``run.finish()`` alone can return before the
                service has flushed it (seen in CI: a 7-byte header and no records), and wandb's own
                ``atexit`` teardown is unreliable in processes that fork, as ``ParallelEnv`` does. It ends
                every wandb run of the process, so only the owner of the process (the entry point) sets it.
        """
        for logger in self.loggers:
            if isinstance(logger, WandbLogger):
                with _preserved_environment():
                    logger.experiment.finish()
                    if wait_for_files:
                        import wandb  # here, not at the top: a csv-only run never loads wandb

                        wandb.teardown()


def logger_from_config(cfg: DictConfig, run_dir: Path) -> RunLogger:
    """The ``logger`` of ``cfg``; a resumed run's wandb id is reused so ``wandb sync`` merges the two."""
    id_file = run_dir / WANDB_RUN_ID_FILE
    logger = instantiate(cfg.logger)(
        run_dir=run_dir,
        exp_name=run_dir.name,
        run_id=id_file.read_text().strip() if id_file.is_file() else None,
        config=OmegaConf.to_container(cfg, resolve=True),
    )
    if logger.wandb_run_id is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        id_file.write_text(logger.wandb_run_id)
    return logger
