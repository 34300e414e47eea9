"""What the recipes run: env factories, the trainers, evaluation, logging, checkpoints.

``model_based/``, ``ppo/`` and ``pearl/`` hold one algorithm each with its helpers, ``config/`` the
recipes' groups, resolvers, schemas and checks, ``run/`` the run directory, checkpoint and loggers; what
the trainers share sits here. The names below are imported on first use (PEP 562), so importing a
light module such as :mod:`torchrl_domino.training.config.groups` builds no trainer.
"""

from __future__ import annotations

import importlib
from typing import Any

# name -> the module that defines it
_EXPORTS = {
    "CheckpointError": "torchrl_domino.training.run.checkpoint",
    "checkpoint_path": "torchrl_domino.training.run.checkpoint",
    "load_checkpoint": "torchrl_domino.training.run.checkpoint",
    "ContextModelUpdater": "torchrl_domino.training.context_updater",
    "NonFiniteLossError": "torchrl_domino.training.context_updater",
    "EncoderPretraining": "torchrl_domino.training.ppo.encoder_sources",
    "freeze": "torchrl_domino.training.ppo.encoder_sources",
    "load_encoder_from_run": "torchrl_domino.training.ppo.encoder_sources",
    "DominoEnvFactory": "torchrl_domino.training.envs",
    "make_env": "torchrl_domino.training.envs",
    "SettingResult": "torchrl_domino.training.evaluation",
    "evaluate_settings": "torchrl_domino.training.evaluation",
    "prediction_errors": "torchrl_domino.training.evaluation",
    "ModelBasedTrainer": "torchrl_domino.training.model_based.trainer",
    "fit_normalizers": "torchrl_domino.training.normalizers",
    "PEARLTrainer": "torchrl_domino.training.pearl.trainer",
    "PPOTrainer": "torchrl_domino.training.ppo.trainer",
    "format_table": "torchrl_domino.training.evaluation_summary",
    "summarize": "torchrl_domino.training.evaluation_summary",
    "RunLogger": "torchrl_domino.training.run.logger",
    "Trainer": "torchrl_domino.training.trainer",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value  # once: later lookups find it here
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
