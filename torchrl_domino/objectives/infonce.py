"""DOMINO's decomposed mutual-information objective (paper Sec. 4.2, Eq. 6–8; Appendix D.3)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.objectives import LossModule

# Private, but TorchRL 0.15 has no public reduction helper, and its own losses call this one: our
# reduction= ("mean", "sum", "none") then means exactly what theirs does.
from torchrl.objectives.utils import _reduce

from torchrl_domino import keys
from torchrl_domino.modules import ContextEncoder, TrajectoryEncoder
from torchrl_domino.objectives.cross_estimators import (
    PairwiseGaussianCritic,
    check_cross_estimator,
    club_terms,
    floored,
)
from torchrl_domino.objectives.functional import info_nce


def _rows(tensors: Sequence[Tensor], event_dims: int) -> Tensor:
    """Tensors ``[*S_k, *event]`` joined along one flat batch dim: ``[Σ_k |S_k|, *event]``."""
    return torch.cat([t.reshape(-1, *t.shape[t.dim() - event_dims :]) for t in tensors])


def _slots_key(history_key: NestedKey) -> NestedKey:
    """``history`` -> ``history_slots``, ``("positive", "history")`` -> ``("positive", "history_slots")``
    (the sampler's convention: a history key's slot ids sit beside it, suffixed ``_slots``)."""
    if isinstance(history_key, str):
        return f"{history_key}_slots"
    return (*history_key[:-1], f"{history_key[-1]}_slots")


class DecomposedInfoNCELoss(LossModule):
    """``L_NCE = Σ_i I_NCE(c_i; T) − Σ_{i≠j} I_NCE(c_i; c_j)`` (Eq. 6), returned as ``−L_NCE``.

    * ``I_NCE(c_i; T)`` (Eq. 7): the query is head i's context ``c_i = g_φ(τ*)_i`` of the anchor
      history; the positive is ``h_w(τ⁺)`` of a trajectory segment from the same confounder setting; the
      K−1 negatives are ``h_w(τ⁻_k)`` of segments from other settings. Temperature 0.004.
    * ``I_NCE(c_i; c_j)`` (Eq. 8): the query is ``c_i``; the positive is ``c_j⁺``, head j's context of
      another history from the same episode; the negatives are ``c_j⁻`` from other episodes.
      Temperature 0.1. Minimising it pushes the heads apart (disentanglement).

    ``cross_estimator`` picks how ``Σ_{i≠j} I(c_i; c_j)`` is estimated (see
    :mod:`~torchrl_domino.objectives.cross_estimators`): ``"paper"`` is Eq. 8 unclamped, a lower bound
    that minimisation drives far below zero (down to about ``−2/τ``) by anti-aligning ``c_j⁺`` with
    ``c_i``; ``"floor"`` clamps each batch-mean estimate at 0; ``"club"`` is CLUB's upper bound with a
    learned Gaussian critic, minimal at independence; ``"none"`` drops the cross terms.

    With ``num_contexts = 1`` there are no cross terms: the loss is MINO's ``−I_NCE(c; T)``, and the
    ``same_episode``/``other_episodes`` entries are not read.

    Beside each history key, an encoder with ``shares_slots`` (the set encoder) also reads
    ``<key>_slots`` when the batch has it (``history_slots``, ``("positive", "history_slots")``, …, as
    :class:`~torchrl_domino.data.ContextBatchSampler` writes them), to run its per-transition network
    once per distinct transition; the estimates are the same without them.

    This is the paper's definition. The official release differs (batch-shuffled positives, other
    ensemble members' batches as negatives); see ``docs/components.md``.

    Returns a TensorDict with:
        * ``loss_infonce``: ``−L_NCE`` (batch-reduced with ``reduction``);
        * ``infonce_trajectory``: ``[N]``, each head's ``I_NCE(c_i; T)`` estimate in nats;
        * ``infonce_cross``: ``[N, N]``, the cross estimates (zero diagonal; InfoNCE, or CLUB's with
          ``"club"``); ``infonce_cross_sum``;
        * ``loss_cross_critic`` (``"club"`` only): the NLL of CLUB's critic, which trains the critic
          alone (sum it with ``loss_infonce``: each reaches only its own parameters);
        * ``log_k``: ``log K``, the ceiling of each InfoNCE estimate.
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
        cross_estimator: str = "floor",
        reduction: str = "mean",
        critic_hidden_size: int = 64,
    ) -> None:
        super().__init__()
        self.cross_estimator = check_cross_estimator(cross_estimator)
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
        self.reduction = reduction
        num_contexts = getattr(context_encoder, "num_contexts", None)
        self.cross_critic = None
        if cross_estimator == "club" and num_contexts is not None and num_contexts > 1:
            self.cross_critic = PairwiseGaussianCritic(
                num_contexts, trajectory_encoder.context_dim, critic_hidden_size
            )

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _encode(self, encoder: nn.Module, tensordict: TensorDictBase, names: Sequence[str]) -> list[Tensor]:
        """``encoder.module`` on the histories at ``names`` (``[*S_k, L, D]`` each), all in one call.

        One call of B + B + B·(K−1) rows instead of three: one matmul per layer instead of three (the
        same math; the step is faster than the three calls, docs/performance.md). A set encoder also
        gets the batch's ``history_slots``, so it runs φ once per distinct stored transition across
        all of them. Returns each entry's output ``[*S_k, *out]``.
        """
        histories = [tensordict.get(getattr(self.tensor_keys, name)) for name in names]
        masks = [tensordict.get(getattr(self.tensor_keys, f"{name}_mask")) for name in names]
        slots = self._slots(encoder, tensordict, names)
        if len(names) == 1:
            return [encoder.module(histories[0], masks[0], *([] if slots is None else slots))]
        extra = [] if slots is None else [_rows(slots, 1)]
        flat = encoder.module(_rows(histories, 2), _rows(masks, 1), *extra)
        sizes = [h.shape[:-2].numel() for h in histories]
        return [
            out.reshape(*h.shape[:-2], *out.shape[1:])
            for out, h in zip(flat.split(sizes), histories, strict=True)
        ]

    def _slots(self, encoder: nn.Module, tensordict: TensorDictBase, names: Sequence[str]) -> list | None:
        """Each name's ``history_slots`` when the encoder shares work between repeated slots and the
        batch has them (the sampler writes them; a hand-built batch may not); else ``None``."""
        if not getattr(encoder, "shares_slots", False):
            return None
        slot_keys = [_slots_key(getattr(self.tensor_keys, name)) for name in names]
        if not all(key in tensordict.keys(True) for key in slot_keys):
            return None
        return [tensordict.get(key) for key in slot_keys]

    def trajectory_terms(self, context: Tensor, positive: Tensor, negatives: Tensor) -> Tensor:
        """``I_NCE(c_i; T)`` per sample and head, ``[B, N]`` (Eq. 7), from ``context`` ``[B, N, m]``
        and the embeddings ``h_w(τ⁺)`` ``[B, m]`` and ``h_w(τ⁻)`` ``[B, K-1, m]``."""
        batch, num_contexts, dim = context.shape
        return info_nce(
            context,
            positive.unsqueeze(1).expand(batch, num_contexts, dim),
            negatives.unsqueeze(1).expand(batch, num_contexts, *negatives.shape[1:]),
            self.trajectory_temperature,
        )

    def cross_terms(self, context: Tensor, same: Tensor, others: Tensor) -> Tensor:
        """``I_NCE(c_i; c_j)`` per sample, ``[B, N(i), N(j)]`` with a zero diagonal (Eq. 8), from
        ``context`` and ``same`` ``[B, N, m]`` (c⁺, same episode) and ``others`` ``[B, K-1, N, m]``."""
        batch, num_contexts, dim = context.shape
        pairs = (batch, num_contexts, num_contexts)
        query = context.unsqueeze(2).expand(*pairs, dim)  # c_i
        positive = same.unsqueeze(1).expand(*pairs, dim)  # c_j⁺
        negatives = others.permute(0, 2, 1, 3).unsqueeze(1)  # [B, 1, N(j), K-1, m]
        negatives = negatives.expand(*pairs, *negatives.shape[-2:])
        cross = info_nce(query, positive, negatives, self.context_temperature)
        off_diagonal = ~torch.eye(num_contexts, dtype=torch.bool, device=cross.device)
        return cross * off_diagonal

    def context_trajectory_terms(self, context: Tensor, tensordict: TensorDictBase) -> Tensor:
        """:meth:`trajectory_terms` with the segments of ``tensordict`` encoded by h_w."""
        positive, negatives = self._encode(self.trajectory_encoder, tensordict, ("positive", "negatives"))
        return self.trajectory_terms(context, positive, negatives)

    def cross_context_terms(self, context: Tensor, tensordict: TensorDictBase) -> Tensor:
        """:meth:`cross_terms` with the histories of ``tensordict`` encoded by g_φ."""
        same, others = self._encode(self.context_encoder, tensordict, ("same_episode", "other_episodes"))
        return self.cross_terms(context, same, others)

    def _needs_cross_histories(self, num_contexts: int) -> bool:
        return num_contexts > 1 and self.cross_estimator in ("paper", "floor")

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        num_contexts = getattr(self.context_encoder, "num_contexts", None)
        if num_contexts is not None and self._needs_cross_histories(num_contexts):
            names = ("history", "same_episode", "other_episodes")
            context, same, others = self._encode(self.context_encoder, tensordict, names)
        else:  # no cross histories to read (or an encoder that does not declare N: encode first)
            (context,) = self._encode(self.context_encoder, tensordict, ("history",))
            same = others = None
        positive, negatives = self._encode(self.trajectory_encoder, tensordict, ("positive", "negatives"))
        trajectory = self.trajectory_terms(context, positive, negatives)  # [B, N]
        num_candidates = tensordict.get(self.tensor_keys.negatives).shape[1] + 1
        per_sample = -trajectory.sum(-1)  # [B]
        out = {}
        if context.shape[1] > 1 and self.cross_estimator == "club":
            if self.cross_critic is None:
                raise ValueError(
                    "cross_estimator='club' needs the encoder's num_contexts at construction; give the "
                    "encoder a num_contexts attribute"
                )
            cross, critic_nll = club_terms(self.cross_critic, context)
            per_sample = per_sample + cross.sum((-2, -1))
            out["loss_cross_critic"] = _reduce(critic_nll, self.reduction)
        elif self._needs_cross_histories(context.shape[1]):
            cross = (
                self.cross_context_terms(context, tensordict)
                if same is None
                else self.cross_terms(context, same, others)
            )
            minimised = floored(cross) if self.cross_estimator == "floor" else cross
            per_sample = per_sample + minimised.sum((-2, -1))
        else:
            cross = context.new_zeros(context.shape[0], context.shape[1], context.shape[1])
        return TensorDict(
            {
                **out,
                "loss_infonce": _reduce(per_sample, self.reduction),
                "infonce_trajectory": trajectory.detach().mean(0),
                "infonce_cross": cross.detach().mean(0),
                "infonce_cross_sum": cross.detach().sum((-2, -1)).mean(),
                "log_k": torch.tensor(math.log(num_candidates)),
            },
            batch_size=[],
        )
