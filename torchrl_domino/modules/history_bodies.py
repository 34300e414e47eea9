"""The two ways an encoder reads a history ``[*, H, D]`` with its mask ``[*, H]`` into one vector.

* ``"mlp"`` (the paper's g_φ, Appendix D.1): normalised slots, masked ones zeroed, flattened with the
  mask, through an MLP (256-128-64 ReLU). Each slot position has its own weights.
* ``"set"`` (permutation-invariant, as system identification, PEARL's per-transition factors and
  neural processes treat evidence): one MLP φ maps every slot ``(s, a, s' − s)`` to a feature, the
  features are pooled over the *valid* slots only, and an MLP ρ maps the pool (and the number of
  valid slots) to the output. A masked slot cannot change the output, a permuted history gives the
  same one, an empty history gives ρ(0, 0), and the parameters do not depend on ``H``, so the pooling
  span is just ``history_len``. ``pooling="attention"`` pools with one learned query instead of the
  mean.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn
from torchrl.modules import MLP

from torchrl_domino.modules.normalizer import Normalizer
from torchrl_domino.utils.checks import check_positive_ints

ARCHITECTURES = ("mlp", "set")
POOLINGS = ("mean", "attention")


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


class FlatHistoryBody(nn.Module):
    """``"mlp"``: :class:`HistoryFeatures` then an MLP, ``[*, H, D], [*, H] -> [*, out_features]``."""

    def __init__(
        self,
        history_len: int,
        feature_dim: int,
        out_features: int,
        hidden_sizes: Sequence[int] = (256, 128, 64),
        activation: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        self.features = HistoryFeatures(history_len, feature_dim)
        self.mlp = MLP(
            in_features=self.features.out_features,
            out_features=out_features,
            num_cells=list(hidden_sizes),
            activation_class=activation,
        )

    @property
    def normalizer(self) -> Normalizer:
        return self.features.normalizer

    def forward(self, history: Tensor, mask: Tensor, slots: Tensor | None = None) -> Tensor:
        """``slots`` is accepted and ignored: each position has its own weights, nothing is shared."""
        return self.mlp(self.features(history, mask))


class SetHistoryBody(nn.Module):
    """``"set"``: ρ(pool_{valid j} φ(slot_j), log(1 + #valid)), ``[*, H, D], [*, H] -> [*, out_features]``.

    Args:
        feature_dim: D of a slot.
        out_features: the output size.
        hidden_sizes: ρ's hidden layers (after the pool).
        slot_hidden_sizes, slot_features: φ's hidden layers and output size (per slot).
        pooling: ``"mean"`` over the valid slots, or ``"attention"`` (one learned query, softmax over
            the valid slots).
    """

    def __init__(
        self,
        feature_dim: int,
        out_features: int,
        hidden_sizes: Sequence[int] = (64,),
        slot_hidden_sizes: Sequence[int] = (128, 128),
        slot_features: int = 64,
        pooling: str = "mean",
        activation: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        check_positive_ints(slot_features=slot_features)
        if pooling not in POOLINGS:
            raise ValueError(f"pooling={pooling!r} is not allowed; choose one of {', '.join(POOLINGS)}")
        self.pooling = pooling
        self.normalizer = Normalizer(feature_dim)
        self.phi = MLP(
            in_features=feature_dim,
            out_features=slot_features,
            num_cells=list(slot_hidden_sizes),
            activation_class=activation,
        )
        if pooling == "attention":
            self.query = nn.Parameter(torch.randn(slot_features) / slot_features**0.5)
        self.rho = nn.Sequential(
            activation(),
            MLP(
                in_features=slot_features + 1,
                out_features=out_features,
                num_cells=list(hidden_sizes),
                activation_class=activation,
            ),
        )

    def slot_features(self, history: Tensor, slots: Tensor | None = None) -> Tensor:
        """φ of every slot, ``[*, H, D] -> [*, H, f]``.

        With ``slots`` ``[*, H]`` (ids such that equal ids hold equal slots, e.g. the storage positions
        :class:`~torchrl_domino.data.ContextBatchSampler` writes as ``history_slots``), φ runs once per
        distinct id and the result is gathered back: the same features and gradients. A training
        batch's 40 000 slots repeat stored transitions about twice over a paper-budget run
        (``benchmarks/train_step.py --slot-reuse``), and φ is most of the set encoder's cost.
        """
        if slots is None:
            return self.phi(self.normalizer(history))
        flat = history.reshape(-1, history.shape[-1])
        distinct, inverse = torch.unique(slots.reshape(-1), return_inverse=True)
        # one row per distinct id (any of its copies: they are equal)
        representative = torch.empty_like(distinct).scatter_(
            0, inverse, torch.arange(inverse.numel(), device=inverse.device)
        )
        features = self.phi(self.normalizer(flat.index_select(0, representative)))
        # float32 for the gather: its backward (index_add) is several times slower in bfloat16 on CPU
        return features.float().index_select(0, inverse).reshape(*history.shape[:-1], -1)

    def forward(self, history: Tensor, mask: Tensor, slots: Tensor | None = None) -> Tensor:
        mask = mask.expand(history.shape[:-1])
        valid = mask.to(history.dtype)  # [*, H]
        features = self.slot_features(history, slots)  # [*, H, f]
        if self.pooling == "mean":
            weights = valid / valid.sum(-1, keepdim=True).clamp_min(1.0)
        else:
            scores = (features @ self.query) / features.shape[-1] ** 0.5
            # a finite fill, not -inf: an empty history then gets weights 0 (and gradients), not NaN
            weights = torch.softmax(scores.masked_fill(~mask, -1e9), dim=-1) * valid
        pooled = (weights.unsqueeze(-1) * features).sum(-2)  # masked slots have weight 0
        # how much evidence the pool holds, as a count: padding a history with masked slots changes nothing
        evidence = valid.sum(-1, keepdim=True).log1p()
        return self.rho(torch.cat([pooled, evidence], dim=-1))


def history_body(
    architecture: str,
    history_len: int,
    feature_dim: int,
    out_features: int,
    hidden_sizes: Sequence[int] | None = None,
    **set_options,
) -> FlatHistoryBody | SetHistoryBody:
    """The ``architecture``'s body (``hidden_sizes`` ``None``: its default). ``set_options``
    (``slot_hidden_sizes``, ``slot_features``, ``pooling``) apply to ``"set"`` only."""
    if architecture not in ARCHITECTURES:
        raise ValueError(
            f"architecture={architecture!r} is not allowed; choose one of {', '.join(ARCHITECTURES)}"
        )
    if architecture == "mlp":
        sizes = (256, 128, 64) if hidden_sizes is None else hidden_sizes
        return FlatHistoryBody(history_len, feature_dim, out_features, sizes)
    sizes = (64,) if hidden_sizes is None else hidden_sizes
    return SetHistoryBody(feature_dim, out_features, sizes, **set_options)
