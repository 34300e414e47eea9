"""The context encoder g_φ of DOMINO (paper Sec. 4.2, Appendix D.1)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.modules import MLP

from torchrl_domino import keys
from torchrl_domino.modules.normalizer import Normalizer


def transition_dim(obs_dim: int, act_dim: int) -> int:
    """Features of one history slot ``(s, a, s' − s)``: ``D = 2·obs_dim + act_dim``."""
    return 2 * obs_dim + act_dim


class HistoryFeatures(nn.Module):
    """Normalised history slots with the masked ones zeroed, flattened, plus the mask itself.

    ``[*, H, D], [*, H] -> [*, H·D + H]``. Zeroing *after* normalisation is what makes a masked
    (pre-episode) slot's content irrelevant; appending the mask lets the network tell a zero
    transition from a missing one.
    """

    def __init__(self, history_len: int, feature_dim: int) -> None:
        super().__init__()
        self.history_len = history_len
        self.feature_dim = feature_dim
        self.normalizer = Normalizer(feature_dim)

    @property
    def out_features(self) -> int:
        return self.history_len * (self.feature_dim + 1)

    def forward(self, history: Tensor, mask: Tensor) -> Tensor:
        mask = mask.expand(history.shape[:-1])
        valid = mask.unsqueeze(-1).to(history.dtype)
        slots = self.normalizer(history) * valid
        return torch.cat([slots.flatten(-2), mask.to(history.dtype)], dim=-1)


class ContextEncoderNet(nn.Module):
    """``g_φ``: ``history [*, H, D]``, ``history_mask [*, H]`` -> ``context [*, N, m]``.

    A trunk of three hidden layers (256-128-64, ReLU, as in T-MCL's encoder) and ``N`` single-layer
    heads, one per disentangled context vector ``c_i ∈ R^m`` (Appendix D.1: "MLPs with 3 hidden layers
    and N output heads which are single-layer MLPs ... a 10-dimensional vector"). The ``N`` heads are
    one ``Linear(64, N·m)`` whose output rows are split per head: the same function as ``N`` separate
    linear layers, in one matmul.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        history_len: int = 10,
        num_contexts: int = 1,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] = (256, 128, 64),
        activation: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        for name, value in (("num_contexts", num_contexts), ("context_dim", context_dim)):
            if value < 1:
                raise ValueError(f"{name}={value} must be >= 1")
        self.num_contexts = num_contexts
        self.context_dim = context_dim
        self.features = HistoryFeatures(history_len, transition_dim(obs_dim, act_dim))
        self.mlp = MLP(
            in_features=self.features.out_features,
            out_features=num_contexts * context_dim,
            num_cells=list(hidden_sizes),
            activation_class=activation,
        )

    def forward(self, history: Tensor, mask: Tensor) -> Tensor:
        flat = self.mlp(self.features(history, mask))
        return flat.unflatten(-1, (self.num_contexts, self.context_dim))


class ContextEncoder(TensorDictModule):
    """``g_φ`` as a TensorDictModule: reads ``history``/``history_mask``, writes ``context``.

    ``context`` has shape ``[*batch, num_contexts, context_dim]`` (the paper's N × m, with N the number
    of confounders and m = 10 for DOMINO; ``num_contexts=1`` is the entangled context of MINO and
    T-MCL). Slots where ``history_mask`` is False do not change the output.

    Call ``fit_normalizer(history, mask)`` on training data before (or between) training phases;
    the statistics are buffers, saved with the ``state_dict``.

    The tensor-level call is ``encoder.module(history, mask)``.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        history_len: int = 10,
        num_contexts: int = 1,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] = (256, 128, 64),
        history_key: NestedKey = keys.HISTORY,
        mask_key: NestedKey = keys.HISTORY_MASK,
        context_key: NestedKey = keys.CONTEXT,
    ) -> None:
        net = ContextEncoderNet(obs_dim, act_dim, history_len, num_contexts, context_dim, hidden_sizes)
        super().__init__(net, in_keys=[history_key, mask_key], out_keys=[context_key])

    @property
    def num_contexts(self) -> int:
        return self.module.num_contexts

    @property
    def context_dim(self) -> int:
        return self.module.context_dim

    @property
    def history_len(self) -> int:
        return self.module.features.history_len

    def fit_normalizer(self, history: Tensor, mask: Tensor) -> None:
        """Fits the slot normalisation on ``history [..., H, D]`` where ``mask [..., H]`` is True."""
        self.module.features.normalizer.fit(history, mask)
