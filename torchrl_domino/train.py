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
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import hydra
import torch
import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.types import RunMode
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf

from torchrl_domino.training.checkpoint import CheckpointError, check_readable, checkpoint_path
from torchrl_domino.training.config_checks import (
    CONFIG_NAME,
    GROUPS,
    RECIPES_DIR,
    ConfigError,
    check_overrides,
    check_sweep,
    encoder_run_overrides,
)
from torchrl_domino.training.context_updater import NonFiniteLossError
from torchrl_domino.training.encoder_sources import (
    build_context_model_from_config,
    freeze,
    load_encoder_from_run,
)
from torchrl_domino.training.model_based import ModelBasedTrainer
from torchrl_domino.training.ppo import PPOTrainer
from torchrl_domino.training.provenance import source_commit
from torchrl_domino.training.report import format_table
from torchrl_domino.training.run_dir import (
    HYDRA_FILES,
    WANDB_RUN_ID_FILE,
    RunDirError,
    check_not_in_use,
    claim_run_dir,
    explicit_run_dir,
    lock_run_dir,
)
from torchrl_domino.training.run_logger import RunLogger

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


def build_logger(cfg: DictConfig, run_dir: Path) -> RunLogger:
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


def _encoder_source(cfg: DictConfig) -> str:
    return cfg.encoder.get("source", "pretrain") if "_target_" not in cfg.encoder else "pretrain"


def build_model_based(cfg: DictConfig, run_dir: Path, resuming: bool) -> ModelBasedTrainer:
    """Algorithm 1: the loss preset's model, the planner and the env, in a ``ModelBasedTrainer``."""
    if _encoder_source(cfg) != "pretrain":
        raise ValueError(f"encoder source {_encoder_source(cfg)!r} works with algo=ppo only; use encoder=mlp")
    env_factory = instantiate(cfg.env)
    model = build_context_model_from_config(cfg, env_factory.info())
    return instantiate(cfg.algo, _convert_="all")(
        model,
        instantiate(cfg.planner),
        env_factory,
        build_logger(cfg, run_dir),
        run_dir,
        seed=cfg.seed,
        progress=cfg.progress,
    )


def build_ppo(cfg: DictConfig, run_dir: Path, resuming: bool) -> PPOTrainer:
    """Algorithm 2: a frozen encoder (from a run, pre-trained here, or none) and PPO over the env."""
    env_factory = instantiate(cfg.env)
    info = env_factory.info()
    source = _encoder_source(cfg)
    encoder, encoder_info = None, {"source": "none"}
    if source == "run":
        encoder, encoder_info = load_encoder_from_run(cfg.encoder.run_dir, info)
    elif source == "pretrain":
        model = build_context_model_from_config(cfg, info)
        if model.context_encoder is None:
            raise ValueError(
                f"loss={model.preset.name} has no context encoder; use encoder=none for plain PPO"
            )
        if not resuming:  # a resumed run loads the pre-trained encoder from its checkpoint
            instantiate(cfg.pretrain)(model, env_factory, seed=cfg.seed, progress=cfg.progress)
        encoder, encoder_info = (
            freeze(model.context_encoder),
            {"source": "pretrain", "preset": model.preset.name},
        )
    elif source != "none":
        raise ValueError(
            f"encoder.source={source!r} is not allowed; choose one of run, none (or encoder=mlp)"
        )
    return instantiate(cfg.algo, _convert_="all")(
        encoder,
        env_factory,
        build_logger(cfg, run_dir),
        run_dir,
        encoder_info,
        seed=cfg.seed,
        progress=cfg.progress,
    )


BUILDERS: dict[type, Callable[[DictConfig, Path, bool], Any]] = {
    ModelBasedTrainer: build_model_based,
    PPOTrainer: build_ppo,
}


def build_trainer(cfg: DictConfig, run_dir: Path, resuming: bool = False):
    """Instantiates every component of ``cfg`` (each from its ``_target_``) into a trainer."""
    trainer_class = get_class(cfg.algo._target_)
    for base, builder in BUILDERS.items():
        if issubclass(trainer_class, base):
            return builder(cfg, run_dir, resuming)
    raise ValueError(
        f"algo._target_={cfg.algo._target_} is not a subclass of {', '.join(b.__name__ for b in BUILDERS)}"
    )


def _encoder_label(cfg: DictConfig, choices) -> str:
    source = _encoder_source(cfg)
    return {"none": "none", "run": "run-encoder"}.get(source, choices["loss"])


def _title(cfg: DictConfig, trainer: Any) -> str:
    """The table's first line, e.g. ``domino on domino_envs/Pendulum-m-l-v0, budget cpu, seed 0: 3
    iterations, 2400 frames, 170 s``."""
    choices = HydraConfig.get().runtime.choices
    counters = trainer.counters
    if choices["algo"] == "mb":
        method, done = choices["loss"], f"{counters.iteration} iterations"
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
        _run_locked(cfg, run_dir, multirun)
    finally:
        lock.release()


def _run_locked(cfg: DictConfig, run_dir: Path, multirun: bool) -> None:
    # In a multirun the directory is named by the run's overrides, so rerunning the sweep's command
    # finds it again: a finished run is skipped and a killed one continues from its checkpoint.
    if multirun and _finished(run_dir):
        log.info("run directory: %s (finished: results.json exists; skipped)", run_dir)
        return
    resuming = cfg.resume is not None or (multirun and checkpoint_path(run_dir).is_file())
    log.info("run directory: %s%s", run_dir, " (resuming)" if resuming else "")
    torch.manual_seed(cfg.seed)
    try:
        if not resuming and checkpoint_path(run_dir).is_file():  # a default-named dir reused
            claim_run_dir(run_dir, overwrite=cfg.overwrite, ignore=HYDRA_FILES)
        if resuming:  # a truncated checkpoint: one line before the build (the load checks the rest)
            check_readable(checkpoint_path(run_dir))
        trainer = build_trainer(cfg, run_dir, resuming=resuming)
        if resuming:
            trainer.resume()
    except (ValueError, TypeError, KeyError, InstantiationException) as error:  # RunDirError too
        raise _fail(_unwrap(error), run_dir, multirun) from None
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
        "commit": source_commit(),
        **trainer.counters.__dict__,
    }
    if hasattr(trainer, "buffer"):
        summary["buffer_size"] = len(trainer.buffer)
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
