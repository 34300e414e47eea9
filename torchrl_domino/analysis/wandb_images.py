"""The analysis PNGs into the run's own wandb run (offline), so ``wandb sync`` uploads them with it.

The run's id (``<run_dir>/wandb_run_id``) is resumed with ``resume="allow"`` through the same
:class:`~torchrl_domino.training.RunLogger` the run logged with (offline, ``dir`` = the run directory):
a new ``<run_dir>/wandb/offline-run-*`` folder with the same id, which ``wandb sync`` merges into the
run. The images go one step after the run's last logged step, since wandb drops rows logged at a step
below the run's current one.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from omegaconf import DictConfig

from torchrl_domino.training.run.logger import RunLogger
from torchrl_domino.training.run.run_dir import WANDB_RUN_ID_FILE

PREFIX = "analysis/"


def wandb_run_id(run_dir: str | Path) -> str | None:
    """The run's wandb id, or ``None`` when it logged no wandb run."""
    path = Path(run_dir) / WANDB_RUN_ID_FILE
    if not path.is_file():
        return None
    return path.read_text().strip() or None


def log_images(
    run_dir: str | Path, images: Mapping[str, str | Path], step: int, cfg: DictConfig | None = None
) -> tuple[str, list[Path]]:
    """Logs ``images`` (name → PNG path) as ``analysis/<name>`` at ``step`` into the run's wandb run;
    returns the run id and the offline folders that hold it now. Raises ``ValueError`` when the run
    has no wandb run."""
    run_dir = Path(run_dir)
    run_id = wandb_run_id(run_dir)
    if run_id is None:
        raise ValueError(f"{run_dir} has no {WANDB_RUN_ID_FILE}: the run logged no wandb run")
    project = "torchrl_domino"
    if cfg is not None and "logger" in cfg:
        project = cfg.logger.get("project", project)
    logger = RunLogger(
        run_dir, exp_name=run_dir.name, wandb=True, csv=False, offline=True, project=project, run_id=run_id
    )
    try:
        logger.log_images({f"{PREFIX}{name}": path for name, path in images.items()}, step=step)
    finally:
        logger.close(wait_for_files=True)
    return run_id, sorted(run_dir.glob(f"wandb/offline-run-*-{run_id}"))
