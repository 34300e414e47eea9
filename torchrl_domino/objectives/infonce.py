"""DOMINO's decomposed mutual-information objective (paper Sec. 4.2, Eq. 6–8; Appendix D.3)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import LossModule
from torchrl.objectives.utils import _reduce

from torchrl_domino import keys
from torchrl_domino.modules import ContextEncoder, TrajectoryEncoder
from torchrl_domino.objectives.functional import info_nce


class DecomposedInfoNCELoss(LossModule):
    """``L_NCE = Σ_i I_NCE(c_i; T) − Σ_{i≠j} I_NCE(c_i; c_j)`` (Eq. 6), returned as ``−L_NCE``.

    * ``I_NCE(c_i; T)`` (Eq. 7): the query is head i's context ``c_i = g_φ(τ*)_i`` of the anchor
      history; the positive is ``h_w(τ⁺)`` of a trajectory segment from the same confounder setting; the
      K−1 negatives are ``h_w(τ⁻_k)`` of segments from other settings. Temperature 0.004.
    * ``I_NCE(c_i; c_j)`` (Eq. 8): the query is ``c_i``; the positive is ``c_j⁺``, head j's context of
      another history from the same episode; the negatives are ``c_j⁻`` from other episodes.
      Temperature 0.1. Minimising it pushes the heads apart (disentanglement).

    ``cross_floor``: the cross terms estimate mutual informations, which are never negative, but the
    InfoNCE estimate can be driven far below zero (down to about ``−2/τ``) by making ``c_j⁺`` *less*
    similar to ``c_i`` than the negatives are — a degenerate optimum that swamps every other term (seen
    on Pendulum: ``Σ I(c_i; c_j) ≈ −34`` nats while ``Σ I(c_i; T) ≈ 1.3``). With ``cross_floor=0.0``
    each batch-mean cross estimate is clamped at 0 from below: minimising it then means driving the
    heads to independence, not beyond. ``None`` keeps the paper's unclamped formula.

    With ``num_contexts = 1`` there are no cross terms: the loss is MINO's ``−I_NCE(c; T)``, and the
    ``same_episode``/``other_episodes`` entries are not read.

    This is the paper's definition. The official release differs (batch-shuffled positives, other
    ensemble members' batches as negatives); see ``docs/components.md``.

    Returns a TensorDict with:
        * ``loss_infonce``: ``−L_NCE`` (batch-reduced with ``reduction``);
        * ``infonce_trajectory``: ``[N]``, each head's ``I_NCE(c_i; T)`` estimate in nats;
        * ``infonce_cross``: ``[N, N]``, ``I_NCE(c_i; c_j)`` (zero diagonal); ``infonce_cross_sum``;
        * ``log_k``: ``log K``, the ceiling of each estimate.
    """

    @dataclass
    class _AcceptedKeys:
        history: NestedKey = keys.HISTORY
        history_mask: NestedKey = keys.HISTORY_MASK
        positive: NestedKey = (keys.POSITIVE, keys.HISTORY)
        positive_mask: NestedKey = (keys.POSITIVE, keys.HISTORY_MASK)
        negatives: NestedKey = (keys.NEGATIVES, keys.HISTORY)
        negatives_mask: NestedKey = (keys.NEGATIVES, keys.HISTORY_MASK)
        same_episode: NestedKey = (keys.SAME_EPISODE, keys.HISTORY)
        same_episode_mask: NestedKey = (keys.SAME_EPISODE, keys.HISTORY_MASK)
        other_episodes: NestedKey = (keys.OTHER_EPISODES, keys.HISTORY)
        other_episodes_mask: NestedKey = (keys.OTHER_EPISODES, keys.HISTORY_MASK)

    default_keys = _AcceptedKeys
    out_keys = ("loss_infonce", "infonce_trajectory", "infonce_cross", "infonce_cross_sum", "log_k")

    def __init__(
        self,
        context_encoder: ContextEncoder,
        trajectory_encoder: TrajectoryEncoder,
        trajectory_temperature: float = 0.004,
        context_temperature: float = 0.1,
        cross_floor: float | None = None,
        reduction: str = "mean",
    ) -> None:
        super().__init__()
        # An encoder that does not declare its context_dim is checked by its first batch instead.
        context_dim = getattr(context_encoder, "context_dim", trajectory_encoder.context_dim)
        if context_dim != trajectory_encoder.context_dim:
            raise ValueError(
                f"context_dim of the context encoder ({context_dim}) and of the "
                f"trajectory encoder ({trajectory_encoder.context_dim}) must match"
            )
        self.context_encoder = context_encoder
        self.trajectory_encoder = trajectory_encoder
        self.trajectory_temperature = trajectory_temperature
        self.context_temperature = context_temperature
        self.cross_floor = cross_floor
        self.reduction = reduction

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _encode_context(self, tensordict: TensorDictBase, key: str) -> Tensor:
        history = tensordict.get(getattr(self.tensor_keys, key))
        mask = tensordict.get(getattr(self.tensor_keys, f"{key}_mask"))
        return self.context_encoder.module(history, mask)

    def _encode_segments(self, tensordict: TensorDictBase, key: str) -> Tensor:
        segment = tensordict.get(getattr(self.tensor_keys, key))
        mask = tensordict.get(getattr(self.tensor_keys, f"{key}_mask"))
        return self.trajectory_encoder.module(segment, mask)

    def context_trajectory_terms(self, context: Tensor, tensordict: TensorDictBase) -> Tensor:
        """``I_NCE(c_i; T)`` per sample and head, ``[B, N]`` (Eq. 7)."""
        positive = self._encode_segments(tensordict, "positive")  # [B, m]
        negatives = self._encode_segments(tensordict, "negatives")  # [B, K-1, m]
        batch, num_contexts, dim = context.shape
        return info_nce(
            context,
            positive.unsqueeze(1).expand(batch, num_contexts, dim),
            negatives.unsqueeze(1).expand(batch, num_contexts, *negatives.shape[1:]),
            self.trajectory_temperature,
        )

    def cross_context_terms(self, context: Tensor, tensordict: TensorDictBase) -> Tensor:
        """``I_NCE(c_i; c_j)`` per sample, ``[B, N(i), N(j)]`` with a zero diagonal (Eq. 8)."""
        same = self._encode_context(tensordict, "same_episode")  # [B, N, m]
        others = self._encode_context(tensordict, "other_episodes")  # [B, K-1, N, m]
        batch, num_contexts, dim = context.shape
        pairs = (batch, num_contexts, num_contexts)
        query = context.unsqueeze(2).expand(*pairs, dim)  # c_i
        positive = same.unsqueeze(1).expand(*pairs, dim)  # c_j⁺
        negatives = others.permute(0, 2, 1, 3).unsqueeze(1)  # [B, 1, N(j), K-1, m]
        negatives = negatives.expand(*pairs, *negatives.shape[-2:])
        cross = info_nce(query, positive, negatives, self.context_temperature)
        off_diagonal = ~torch.eye(num_contexts, dtype=torch.bool, device=cross.device)
        return cross * off_diagonal

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        context = self._encode_context(tensordict, "history")  # [B, N, m]
        trajectory = self.context_trajectory_terms(context, tensordict)  # [B, N]
        num_candidates = tensordict.get(self.tensor_keys.negatives).shape[1] + 1
        loss = _reduce(-trajectory.sum(-1), self.reduction)
        if context.shape[1] > 1:
            cross = self.cross_context_terms(context, tensordict)
            if self.cross_floor is None:
                loss = loss + _reduce(cross.sum((-2, -1)), self.reduction)
            else:
                loss = loss + cross.mean(0).clamp_min(self.cross_floor).sum()
        else:
            cross = context.new_zeros(context.shape[0], 1, 1)
        return TensorDict(
            {
                "loss_infonce": loss,
                "infonce_trajectory": trajectory.detach().mean(0),
                "infonce_cross": cross.detach().mean(0),
                "infonce_cross_sum": cross.detach().sum((-2, -1)).mean(),
                "log_k": torch.tensor(math.log(num_candidates)),
            },
            batch_size=[],
        )
