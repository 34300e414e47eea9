"""What the recipes run: env factories, the model-based trainer, evaluation, logging, checkpoints."""

from torchrl_domino.training.checkpoint import CheckpointError, checkpoint_path, load_checkpoint
from torchrl_domino.training.envs import DominoEnvFactory, make_env
from torchrl_domino.training.evaluation import SettingResult, evaluate_settings, prediction_errors
from torchrl_domino.training.model_based import ModelBasedTrainer, NonFiniteLossError
from torchrl_domino.training.report import format_table, summarize
from torchrl_domino.training.run_logger import RunLogger

__all__ = [
    "CheckpointError",
    "DominoEnvFactory",
    "ModelBasedTrainer",
    "NonFiniteLossError",
    "RunLogger",
    "SettingResult",
    "checkpoint_path",
    "evaluate_settings",
    "format_table",
    "load_checkpoint",
    "make_env",
    "prediction_errors",
    "summarize",
]
