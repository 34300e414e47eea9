"""``python -m torchrl_domino.train <overrides>`` (or ``domino-train``): run a recipe.

Examples::

    python -m torchrl_domino.train budget=cpu                       # DOMINO on Pendulum-m-l, minutes
    python -m torchrl_domino.train recipe=mb_mino env=halfcheetah_m_d seed=1
    python -m torchrl_domino.train budget=smoke logger=csv hydra.run.dir=/tmp/run
    python -m torchrl_domino.train resume=/tmp/run                  # continue a killed run

The run directory (``hydra.run.dir``) holds ``.hydra/`` (the resolved config and the overrides),
``checkpoints/last.pt``, ``csv/``, ``wandb/`` and ``results.json``. See docs/quickstart.md.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

import hydra
import torch
import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from torchrl_domino.training.checkpoint import CheckpointError, checkpoint_path
from torchrl_domino.training.config_checks import CONFIG_NAME, RECIPES_DIR, ConfigError, check_overrides
from torchrl_domino.training.model_based import NonFiniteLossError
from torchrl_domino.training.report import format_table

WANDB_RUN_ID_FILE = "wandb_run_id"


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
    checkpoint_path(run_dir)  # resolved early so a missing checkpoint is reported before any work
    if not checkpoint_path(run_dir).is_file():
        raise CheckpointError(f"resume={run_dir}: no checkpoint at {checkpoint_path(run_dir)}")
    original = [o for o in yaml.safe_load(saved.read_text()) or [] if not o.startswith("hydra.run.dir=")]
    return [*original, f"hydra.run.dir={run_dir}", f"resume={run_dir}"]


def _unwrap(error: BaseException) -> BaseException:
    """The user's error inside Hydra's ``InstantiationException`` wrapper."""
    while isinstance(error, InstantiationException) and error.__cause__ is not None:
        error = error.__cause__
    return error


def build_trainer(cfg: DictConfig, run_dir: Path):
    """Instantiates every component of ``cfg`` (each from its ``_target_``) into a trainer."""
    env_factory = instantiate(cfg.env)
    info = env_factory.info()
    model = instantiate(cfg.loss)(
        obs_dim=info.obs_dim,
        act_dim=info.act_dim,
        num_confounders=len(info.confounder_space.names),
        encoder_factory=instantiate(cfg.encoder, _convert_="all"),
        dynamics_factory=instantiate(cfg.dynamics, _convert_="all"),
    )
    id_file = run_dir / WANDB_RUN_ID_FILE
    logger = instantiate(cfg.logger)(
        run_dir=run_dir,
        exp_name=run_dir.name,
        run_id=id_file.read_text().strip() if id_file.is_file() else None,
        config=OmegaConf.to_container(cfg, resolve=True),
    )
    if logger.wandb_run_id is not None:
        id_file.write_text(logger.wandb_run_id)
    return instantiate(cfg.algo)(
        model,
        instantiate(cfg.planner),
        env_factory,
        logger,
        run_dir,
        seed=cfg.seed,
        progress=cfg.progress,
    )


def run(cfg: DictConfig) -> None:
    """The Hydra task: build, (resume,) train, print the table, write ``results.json``."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    torch.manual_seed(cfg.seed)
    try:
        trainer = build_trainer(cfg, run_dir)
        if cfg.resume is not None:
            trainer.resume()
    except (ValueError, TypeError, KeyError, InstantiationException) as error:
        raise SystemExit(f"error: {_unwrap(error)}") from None
    try:
        results = trainer.train()
    except NonFiniteLossError as error:
        raise SystemExit(f"error: {error}") from None
    choices = HydraConfig.get().runtime.choices
    title = (
        f"{choices['loss']} on {cfg.env.env_id}, budget {choices['budget']}, seed {cfg.seed}: "
        f"{trainer.counters.iteration} iterations, {trainer.counters.frames} frames, "
        f"{trainer.counters.seconds:.0f} s"
    )
    table = format_table(results, title)
    print(table)
    summary = {
        "iterations": trainer.counters.iteration,
        "frames": trainer.counters.frames,
        "gradient_steps": trainer.counters.gradient_steps,
        "buffer_size": len(trainer.buffer),
        "seconds": trainer.counters.seconds,
        "history": trainer.counters.history,
    }
    (run_dir / "results.json").write_text(json.dumps(summary, indent=1))
    (run_dir / "table.txt").write_text(table + "\n")
    if trainer.logger is not None:
        trainer.logger.close()


_hydra_main = hydra.main(config_path=str(RECIPES_DIR), config_name=CONFIG_NAME, version_base="1.3")(run)


def main(argv: Sequence[str] | None = None) -> None:
    """Checks the overrides (one-line errors), then hands them to Hydra."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        overrides = resume_overrides(argv)
        check_overrides([o for o in overrides if not o.startswith("--")])
    except (ConfigError, CheckpointError) as error:
        raise SystemExit(f"error: {error}") from None
    sys.argv = [sys.argv[0], *overrides]
    _hydra_main()


if __name__ == "__main__":
    main()
