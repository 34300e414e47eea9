"""The Ray launcher: every job of a Hydra multirun becomes one Ray task, run where Ray places it.

Each task sets up Hydra's state in its worker (as Hydra's joblib launcher does in a loky worker), loads
the job's config and calls Hydra's ``run_job``, so a job writes the same run directory, with the same
``.hydra/`` files, whichever launcher ran it. The run directories must be on a file system every node
sees, and every node needs this package installed (or ``init.runtime_env``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, configure_log, filter_overrides, run_job, setup_globals
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, OmegaConf, open_dict

log = logging.getLogger(__name__)


def execute_job(
    index: int,
    overrides: Sequence[str],
    hydra_context: HydraContext,
    config: DictConfig,
    task_function: TaskFunction,
    singleton_state: dict[Any, Any],
) -> JobReturn:
    """One job, in a Ray worker: Hydra's state, the job's own config, then ``run_job``."""
    setup_globals()
    Singleton.set_state(singleton_state)
    sweep_config = hydra_context.config_loader.load_sweep_config(config, list(overrides))
    with open_dict(sweep_config):
        sweep_config.hydra.job.id = f"{sweep_config.hydra.job.name}_{index}"
        sweep_config.hydra.job.num = index
    HydraConfig.instance().set_config(sweep_config)
    return run_job(
        hydra_context=hydra_context,
        config=sweep_config,
        task_function=task_function,
        job_dir_key="hydra.sweep.dir",
        job_subdir_key="hydra.sweep.subdir",
    )


def _import_ray():
    try:
        import ray
    except ImportError as error:  # the launcher's config is registered without Ray; running needs it
        raise ImportError("hydra/launcher=ray needs Ray: pip install 'torchrl-domino[ray]'") from error
    return ray


class RayLauncher(Launcher):
    """Runs a batch of jobs as Ray tasks and waits for all of them (see :class:`RayLauncherConf`)."""

    def __init__(
        self,
        address: str | None = None,
        num_cpus: float = 1,
        num_gpus: float = 0,
        max_retries: int = 3,
        init: dict[str, Any] | None = None,
    ) -> None:
        self.address = address
        self.num_cpus = num_cpus
        self.num_gpus = num_gpus
        self.max_retries = max_retries
        self.init = dict(init or {})
        self.config: DictConfig | None = None
        self.task_function: TaskFunction | None = None
        self.hydra_context: HydraContext | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config = config
        self.task_function = task_function
        self.hydra_context = hydra_context

    def _connect(self, ray) -> None:
        if ray.is_initialized():
            return
        init = (
            OmegaConf.to_container(self.init, resolve=True) if OmegaConf.is_config(self.init) else self.init
        )
        ray.init(address=self.address, **init)

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        assert self.config is not None and self.task_function is not None and self.hydra_context is not None
        ray = _import_ray()
        setup_globals()
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        sweep_dir.mkdir(parents=True, exist_ok=True)
        self._connect(ray)
        log.info("Ray is launching %d jobs, sweep output dir: %s", len(job_overrides), sweep_dir)
        for index, overrides in enumerate(job_overrides):
            log.info("\t#%d : %s", initial_job_idx + index, " ".join(filter_overrides(overrides)))
        remote_job = ray.remote(num_cpus=self.num_cpus, num_gpus=self.num_gpus, max_retries=self.max_retries)(
            execute_job
        )
        singleton_state = Singleton.get_state()
        futures = [
            remote_job.remote(
                initial_job_idx + index,
                list(overrides),
                self.hydra_context,
                self.config,
                self.task_function,
                singleton_state,
            )
            for index, overrides in enumerate(job_overrides)
        ]
        return ray.get(futures)
