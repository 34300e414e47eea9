"""The trajectory encoder h_w of DOMINO's I_NCE(c_i; T) (paper Eq. 7)."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.modules import MLP

from torchrl_domino import keys
from torchrl_domino.modules.context_encoder import HistoryFeatures, transition_dim


class TrajectoryEncoderNet(nn.Module):
    """``h_w``: a segment ``[*, L, D]`` (history format) with its mask ``[*, L]`` -> ``[*, m]``.

    "Both the positive trajectory ... and negative trajectory ... are encoded to R^m by h_w" (Sec.
    4.2). The paper gives no architecture; this one mirrors ``g_φ``: normalised, masked slots,
    flattened, through a 256-128-64 ReLU MLP to one ``m``-vector. One vector per segment keeps the K
    segments of every anchor cheap (a per-transition encoder costs L times more).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        segment_len: int = 10,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] = (256, 128, 64),
        activation: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        self.context_dim = context_dim
        self.features = HistoryFeatures(segment_len, transition_dim(obs_dim, act_dim))
        self.mlp = MLP(
            in_features=self.features.out_features,
            out_features=context_dim,
            num_cells=list(hidden_sizes),
            activation_class=activation,
        )

    def forward(self, segment: Tensor, mask: Tensor) -> Tensor:
        return self.mlp(self.features(segment, mask))


class TrajectoryEncoder(TensorDictModule):
    """``h_w`` as a TensorDictModule (by default on ``("positive", "history")`` and its mask).

    The tensor-level call, used by the loss for positives and negatives alike, is
    ``encoder.module(segment, mask)`` with any leading dims; segments are ``segment_len`` long.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        segment_len: int = 10,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] = (256, 128, 64),
        segment_key: NestedKey = (keys.POSITIVE, keys.HISTORY),
        mask_key: NestedKey = (keys.POSITIVE, keys.HISTORY_MASK),
        embedding_key: NestedKey = (keys.POSITIVE, "embedding"),
    ) -> None:
        net = TrajectoryEncoderNet(obs_dim, act_dim, segment_len, context_dim, hidden_sizes)
        super().__init__(net, in_keys=[segment_key, mask_key], out_keys=[embedding_key])

    @property
    def context_dim(self) -> int:
        return self.module.context_dim

    def fit_normalizer(self, segment: Tensor, mask: Tensor) -> None:
        self.module.features.normalizer.fit(segment, mask)
