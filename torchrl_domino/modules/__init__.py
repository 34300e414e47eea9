"""Models: the context encoder g_φ, the trajectory encoder h_w and the contextual dynamics f_ϕ."""

from torchrl_domino.modules.context_encoder import ContextEncoder, ContextEncoderNet, transition_dim
from torchrl_domino.modules.context_policy import ContextConditionedMLP, make_actor, make_critic
from torchrl_domino.modules.dynamics import CONTEXT_MODES, ContextualDynamics, ContextualDynamicsNet
from torchrl_domino.modules.encoder_contract import context_shape, fit_encoder_normalizer
from torchrl_domino.modules.normalizer import Normalizer
from torchrl_domino.modules.trajectory_encoder import TrajectoryEncoder, TrajectoryEncoderNet

__all__ = [
    "CONTEXT_MODES",
    "ContextConditionedMLP",
    "ContextEncoder",
    "ContextEncoderNet",
    "ContextualDynamics",
    "ContextualDynamicsNet",
    "Normalizer",
    "TrajectoryEncoder",
    "TrajectoryEncoderNet",
    "context_shape",
    "fit_encoder_normalizer",
    "make_actor",
    "make_critic",
    "transition_dim",
]
