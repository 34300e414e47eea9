"""Models: the context encoder g_φ, the trajectory encoder h_w, the contextual dynamics f_ϕ and RIA's
relational head."""

from torchrl_domino.modules.context_encoder import ContextEncoder, ContextEncoderNet
from torchrl_domino.modules.context_policy import (
    ContextConditionedMLP,
    make_actor,
    make_critic,
    update_input_norms,
)
from torchrl_domino.modules.dynamics import CONTEXT_MODES, ContextualDynamics, ContextualDynamicsNet
from torchrl_domino.modules.encoder_contract import (
    context_shape,
    encode_context,
    fit_encoder_normalizer,
    reads_history,
)
from torchrl_domino.modules.normalizer import Normalizer
from torchrl_domino.modules.oracle_encoder import OracleContextEncoder
from torchrl_domino.modules.relational_head import RelationalHead
from torchrl_domino.modules.running_normalizer import RunningNormalizer
from torchrl_domino.modules.trajectory_encoder import TrajectoryEncoder, TrajectoryEncoderNet
from torchrl_domino.transitions import transition_dim

__all__ = [
    "CONTEXT_MODES",
    "ContextConditionedMLP",
    "ContextEncoder",
    "ContextEncoderNet",
    "ContextualDynamics",
    "ContextualDynamicsNet",
    "Normalizer",
    "OracleContextEncoder",
    "RelationalHead",
    "RunningNormalizer",
    "TrajectoryEncoder",
    "TrajectoryEncoderNet",
    "context_shape",
    "encode_context",
    "fit_encoder_normalizer",
    "make_actor",
    "make_critic",
    "reads_history",
    "transition_dim",
    "update_input_norms",
]
