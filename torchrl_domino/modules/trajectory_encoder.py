"""The trajectory encoder h_w of DOMINO's I_NCE(c_i; T) (paper Eq. 7)."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.modules import MLP

from torchrl_domino import keys
from torchrl_domino.modules.context_encoder import transition_dim
from torchrl_domino.modules.normalizer import Normalizer


class TrajectoryEncoderNet(nn.Module):
    """``h_w``: a segment ``[*, L, D]`` (history format) with its mask ``[*, L]`` -> ``[*, m]``.

    "Both the positive trajectory ... and negative trajectory ... are encoded to R^m by h_w" (Sec.
    4.2). The paper gives no architecture; this one embeds each transition with an MLP, averages the
    valid ones and projects to ``m``: it accepts segments of any length ``L`` and ignores masked slots.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] = (128, 128),
        activation: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        feature_dim = transition_dim(obs_dim, act_dim)
        self.context_dim = context_dim
        self.normalizer = Normalizer(feature_dim)
        self.embed = MLP(
            in_features=feature_dim,
            out_features=hidden_sizes[-1],
            num_cells=list(hidden_sizes[:-1]),
            activation_class=activation,
            activate_last_layer=True,
        )
        self.project = nn.Linear(hidden_sizes[-1], context_dim)

    def forward(self, segment: Tensor, mask: Tensor) -> Tensor:
        embedded = self.embed(self.normalizer(segment))
        weights = mask.to(embedded.dtype).unsqueeze(-1)
        pooled = (embedded * weights).sum(-2) / weights.sum(-2).clamp_min(1.0)
        return self.project(pooled)


class TrajectoryEncoder(TensorDictModule):
    """``h_w`` as a TensorDictModule (by default on ``("positive", "history")`` and its mask).

    The tensor-level call, used by the loss for positives and negatives alike, is
    ``encoder.module(segment, mask)`` with any leading dims.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] = (128, 128),
        segment_key: NestedKey = (keys.POSITIVE, keys.HISTORY),
        mask_key: NestedKey = (keys.POSITIVE, keys.HISTORY_MASK),
        embedding_key: NestedKey = (keys.POSITIVE, "embedding"),
    ) -> None:
        net = TrajectoryEncoderNet(obs_dim, act_dim, context_dim, hidden_sizes)
        super().__init__(net, in_keys=[segment_key, mask_key], out_keys=[embedding_key])

    @property
    def context_dim(self) -> int:
        return self.module.context_dim

    def fit_normalizer(self, segment: Tensor, mask: Tensor) -> None:
        self.module.normalizer.fit(segment, mask)


__all__ = ["TrajectoryEncoder", "TrajectoryEncoderNet"]
