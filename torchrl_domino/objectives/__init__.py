"""Loss modules: decomposed InfoNCE (its cross estimators as objects), transition prediction, RIA's
relation loss, their sum, and the baseline presets."""

from torchrl_domino.objectives import functional
from torchrl_domino.objectives.cross_estimators import CrossEstimator, CrossTerms, make_cross_estimator
from torchrl_domino.objectives.domino import DominoLoss
from torchrl_domino.objectives.infonce import DecomposedInfoNCELoss
from torchrl_domino.objectives.kl_penalty_ppo import IterationKLPENPPOLoss
from torchrl_domino.objectives.pearl import PEARLLoss
from torchrl_domino.objectives.prediction import PredictionLoss
from torchrl_domino.objectives.presets import (
    PRESETS,
    ContextModel,
    ContextPreset,
    build_context_model,
    get_preset,
)
from torchrl_domino.objectives.relational import RelationalInterventionLoss

__all__ = [
    "PRESETS",
    "ContextModel",
    "ContextPreset",
    "CrossEstimator",
    "CrossTerms",
    "DecomposedInfoNCELoss",
    "DominoLoss",
    "IterationKLPENPPOLoss",
    "PEARLLoss",
    "PredictionLoss",
    "RelationalInterventionLoss",
    "build_context_model",
    "functional",
    "get_preset",
    "make_cross_estimator",
]
