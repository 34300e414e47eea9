"""``python -m torchrl_domino.train <overrides>`` (or ``domino-train``): run a recipe.

Examples::

    python -m torchrl_domino.train budget=cpu                       # DOMINO on Pendulum-m-l, minutes
    python -m torchrl_domino.train recipe=mb_mino env=halfcheetah_m_d seed=1
    python -m torchrl_domino.train budget=smoke logger=csv hydra.run.dir=/tmp/run
    python -m torchrl_domino.train resume=/tmp/run                  # continue a killed run
    python -m torchrl_domino.train -m recipe=mb_domino,mb_none env=pendulum_m_l,halfcheetah_m_d \
        seed=0,1,2 budget=medium                                    # a grid; rerun it to resume it

The run directory (``hydra.run.dir``) holds ``.hydra/`` (the resolved config and the overrides),
``train.log``, ``checkpoints/last.pt``, ``csv/``, ``wandb/``, ``table.txt`` and ``results.json``; it is
printed when the run starts and when it ends. A directory that already holds a run is refused (resume it,
or pass ``overwrite=true``). See docs/quickstart.md.

With ``-m`` (Hydra's multirun) each run goes to ``<hydra.sweep.dir>/<its overrides>`` and runs on the
launcher ``hydra/launcher`` names: ``joblib`` (the default: parallel on this machine), ``submitit_slurm``
or ``submitit_local`` (``pip install '.[slurm]'``), ``ray`` (``pip install '.[ray]'``). A run whose
``results.json`` exists is skipped and one with a checkpoint resumes, so rerunning a sweep's command
finishes it. See docs/recipes.md, "Sweeps".
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import hydra
import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.types import RunMode
from hydra.utils import get_class
from omegaconf import DictConfig

from torchrl_domino.training.config.checks import (
    ConfigError,
    check_overrides,
    check_sweep,
    encoder_run_overrides,
)
from torchrl_domino.training.config.groups import CONFIG_NAME, GROUPS, RECIPES_DIR
from torchrl_domino.training.context_updater import NonFiniteLossError
from torchrl_domino.training.evaluation_summary import format_table
from torchrl_domino.training.ppo.encoder_sources import encoder_source
from torchrl_domino.training.run.checkpoint import (
    CheckpointError,
    check_readable,
    checkpoint_path,
    seed_global_rngs,
)
from torchrl_domino.training.run.provenance import source_commit
from torchrl_domino.training.run.run_dir import (
    HYDRA_FILES,
    RunDirError,
    RunLock,
    check_not_in_use,
    claim_run_dir,
    discard_unstarted_run,
    earlier_run_files,
    explicit_run_dir,
    lock_run_dir,
)
from torchrl_domino.training.trainer import Trainer
from torchrl_domino.utils.machine import machine_header, machine_info

log = logging.getLogger("torchrl_domino")
MULTIRUN_FLAGS = ("-m", "--multirun")


def resume_overrides(overrides: Sequence[str]) -> list[str]:
    """``resume=<run_dir>`` → that run's own overrides, its run directory and the resume flag."""
    resume = [o for o in overrides if o.startswith("resume=")]
    if not resume:
        return list(overrides)
    run_dir = Path(resume[-1].split("=", 1)[1]).expanduser().resolve()
    others = [o for o in overrides if not o.startswith("resume=")]
    if others:
        raise ConfigError(f"resume={run_dir} reuses that run's config; drop the other overrides {others}")
    saved = run_dir / ".hydra" / "overrides.yaml"
    if not saved.is_file():
        raise CheckpointError(f"resume={run_dir}: no {saved}; is it the directory of a torchrl_domino run?")
    if not checkpoint_path(run_dir).is_file():
        raise CheckpointError(f"resume={run_dir}: no checkpoint at {checkpoint_path(run_dir)}")
    check_readable(checkpoint_path(run_dir))  # a truncated file: one line now, not after the build
    original = [o for o in yaml.safe_load(saved.read_text()) or [] if not o.startswith("hydra.run.dir=")]
    return [*original, f"hydra.run.dir={run_dir}", f"resume={run_dir}"]


def _unwrap(error: BaseException) -> BaseException:
    """The user's error inside Hydra's ``InstantiationException`` wrapper."""
    while isinstance(error, InstantiationException) and error.__cause__ is not None:
        error = error.__cause__
    return error


def build_trainer(cfg: DictConfig, run_dir: Path, resuming: bool = False) -> Trainer:
    """The trainer ``algo._target_`` names, built from ``cfg`` by its :meth:`Trainer.from_config`."""
    trainer_class = get_class(cfg.algo._target_)
    if not (isinstance(trainer_class, type) and issubclass(trainer_class, Trainer)):
        raise ValueError(
            f"algo._target_={cfg.algo._target_} is not a torchrl_domino.training.Trainer subclass"
        )
    return trainer_class.from_config(cfg, run_dir, resuming)


def _encoder_label(cfg: DictConfig, choices) -> str:
    source = encoder_source(cfg)
    return {"none": "none", "run": "run-encoder"}.get(source, choices["loss"])


def _title(cfg: DictConfig, trainer: Any) -> str:
    """The table's first line, e.g. ``domino on domino_envs/Pendulum-m-l-v0, budget cpu, seed 0: 3
    iterations, 2400 frames, 170 s``."""
    choices = HydraConfig.get().runtime.choices
    counters = trainer.counters
    if choices["algo"] == "mb":
        method, done = choices["loss"], f"{counters.iteration} iterations"
    elif choices["algo"] == "pearl":
        method, done = "pearl", f"{counters.iterations} iterations"
    else:
        method, done = f"ppo+{_encoder_label(cfg, choices)}", f"{counters.updates} updates"
    return (
        f"{method} on {cfg.env.env_id}, budget {choices['budget']}, seed {cfg.seed}: "
        f"{done}, {counters.frames} frames, {counters.seconds:.0f} s"
    )


class RunFailedError(RuntimeError):
    """A run of a multirun stopped with a one-line error (the launcher reports it; the others go on)."""


def _fail(error: BaseException, run_dir: Path, multirun: bool) -> BaseException:
    log.error("error: %s (run directory: %s)", error, run_dir)  # into train.log; stderr gets it below
    if multirun:  # SystemExit would take the launcher's worker down; Hydra records an Exception per job
        return RunFailedError(f"{error} (run directory: {run_dir})")
    return SystemExit(f"error: {error}")


def _finished(run_dir: Path) -> bool:
    return (run_dir / "results.json").is_file()


def run(cfg: DictConfig) -> None:
    """The Hydra task: lock the run directory, build, (resume,) train, print the table, write
    ``results.json``."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines would break the table
    multirun = HydraConfig.get().mode == RunMode.MULTIRUN
    try:  # one run per directory, for this process's life (the kernel drops the lock if it is killed)
        lock = lock_run_dir(run_dir)
    except RunDirError as error:
        raise _fail(error, run_dir, multirun) from None
    try:
        _run_locked(cfg, run_dir, multirun, lock)
    finally:
        lock.release()


def _run_locked(cfg: DictConfig, run_dir: Path, multirun: bool, lock: RunLock) -> None:
    # In a multirun the directory is named by the run's overrides, so rerunning the sweep's command
    # finds it again: a finished run is skipped and a killed one continues from its checkpoint.
    if multirun and _finished(run_dir):
        log.info("run directory: %s (finished: results.json exists; skipped)", run_dir)
        return
    resuming = cfg.resume is not None or (multirun and checkpoint_path(run_dir).is_file())
    log.info("run directory: %s%s", run_dir, " (resuming)" if resuming else "")
    seed_global_rngs(cfg.seed)
    before = earlier_run_files(run_dir, ignore=HYDRA_FILES)  # an earlier run's, kept if this one fails
    try:
        if not resuming and checkpoint_path(run_dir).is_file():  # a default-named dir reused
            claim_run_dir(run_dir, overwrite=cfg.overwrite, ignore=HYDRA_FILES)
        if resuming:  # a truncated checkpoint: one line before the build (the load checks the rest)
            check_readable(checkpoint_path(run_dir))
        trainer = build_trainer(cfg, run_dir, resuming=resuming)
        if resuming:
            trainer.resume()
    except (ValueError, TypeError, KeyError, InstantiationException) as error:  # RunDirError too
        failure = _fail(_unwrap(error), run_dir, multirun)
        if not resuming and not isinstance(error, RunDirError):  # a bad value: leave no run behind
            discard_unstarted_run(run_dir, lock, keep=before)
        raise failure from None
    machine = machine_info()
    commit = source_commit()  # at the start: the code that runs, not what the checkout holds at the end
    log.info("%s", machine_header(machine))
    dtypes = trainer.compute_dtypes()
    if dtypes:
        log.info("compute dtype: %s", "; ".join(f"{part} {reason}" for part, reason in dtypes.items()))
    try:
        results = trainer.train()
    except NonFiniteLossError as error:
        raise _fail(error, run_dir, multirun) from None
    choices = HydraConfig.get().runtime.choices
    table = format_table(results, _title(cfg, trainer))
    summary = {
        "algo": choices["algo"],
        "choices": {group: choices.get(group) for group in GROUPS},
        "seed": cfg.seed,
        "overrides": list(HydraConfig.get().overrides.task),
        "commit": commit,
        "machine": machine,
        "compute_dtype": dtypes,
        **trainer.summary(),
    }
    (run_dir / "results.json").write_text(json.dumps(summary, indent=1))
    (run_dir / "table.txt").write_text(table + "\n")
    if trainer.logger is not None:
        trainer.logger.close(wait_for_files=True)
    log.info("%s", table)
    log.info("run directory: %s (table.txt, results.json, train.log, checkpoints/)", run_dir)


_hydra_main = hydra.main(config_path=str(RECIPES_DIR), config_name=CONFIG_NAME, version_base="1.3")(run)


def main(argv: Sequence[str] | None = None) -> None:
    """Checks the overrides (one-line errors), then hands them to Hydra."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        overrides = encoder_run_overrides(resume_overrides(argv))
        # Hydra's own flags (--cfg job, --help, -m, ...) pass through; overrides are key=value or ~key.
        plain = [o for o in overrides if not o.startswith("-") and ("=" in o or o.startswith("~"))]
        if any(flag in overrides for flag in MULTIRUN_FLAGS):
            check_sweep(plain)  # every run of the grid, before the launcher starts any
        else:
            cfg = check_overrides(plain)
            run_dir = explicit_run_dir(overrides)
            if run_dir is not None and not any(o.startswith("-") for o in overrides):
                check_not_in_use(run_dir)  # before Hydra writes .hydra/ into a live run's directory
                if cfg.resume is None:
                    claim_run_dir(run_dir, overwrite=cfg.overwrite)
    except (ConfigError, CheckpointError, RunDirError) as error:
        raise SystemExit(f"error: {error}") from None
    sys.argv = [sys.argv[0], *overrides]
    _hydra_main()


if __name__ == "__main__":
    main()
