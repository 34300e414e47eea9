"""TorchRL's ``TanhNormal(loc, scale, low, high)`` written out on tensors: its draw, its deterministic
sample and its log-probability, term by term as TorchRL computes them, without the distribution object.

Why: a ``TanhNormal`` is a ``TransformedDistribution`` whose every construction checks its bounds, builds
an ``Independent(Normal)`` and a chain of torch ``Transform`` objects, and scores through them. For PPO's
64 × 64 MLPs that costs more than the network: ~40% of a Pendulum collection step and most of TorchRL's
PPO loss (docs/performance.md). :class:`~torchrl_domino.modules.context_policy.TanhNormalActor` (the
policy's forward) and :class:`~torchrl_domino.objectives.IterationKLPENPPOLoss` (the loss's ``written``
path) use these; ``tests/test_tanh_normal.py`` checks them against ``TanhNormal``.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import Tensor

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


class TanhBounds:
    """An action box's centre, half-width and log half-width, as ``TanhNormal``'s affine map has them
    (``low``, ``high``: ``[act]``)."""

    def __init__(self, low: Tensor, high: Tensor) -> None:
        self.middle, self.half_range = (high + low) / 2, (high - low) / 2
        self.log_half_range = self.half_range.abs().log()

    def to(self, like: Tensor) -> TanhBounds:
        """These bounds on ``like``'s device and dtype (itself when they already are)."""
        if self.middle.device == like.device and self.middle.dtype == like.dtype:
            return self
        moved = copy.copy(self)
        moved.middle, moved.half_range, moved.log_half_range = (
            t.to(like) for t in (self.middle, self.half_range, self.log_half_range)
        )
        return moved


def safe_tanh(x: Tensor) -> Tensor:
    """``tanh`` clamped to ±(1 − the dtype's resolution), TorchRL's ``SafeTanhTransform``."""
    limit = 1.0 - torch.finfo(x.dtype).resolution
    return x.tanh().clamp(-limit, limit)


def tanh_normal_log_prob_pre_tanh(
    pre_tanh: Tensor, loc: Tensor, scale: Tensor, log_half_range: Tensor
) -> Tensor:
    """log-density ``[*]`` of a ``TanhNormal(loc, scale)`` (``[*, act]``) mapped onto bounds of half-width
    ``exp(log_half_range)``, at the action whose value before the tanh is ``pre_tanh``, summed over the
    action: TorchRL's ``TanhNormal.log_prob`` term by term (the Normal's density, minus the tanh's and the
    affine map's log-Jacobians as ``TanhTransform`` and ``AffineTransform`` compute them)."""
    normal = -((pre_tanh - loc) ** 2) / (2 * scale**2) - scale.log() - _LOG_SQRT_2PI
    log_det = 2.0 * (math.log(2.0) - pre_tanh - torch.nn.functional.softplus(-2.0 * pre_tanh))
    return -(log_det + log_half_range).sum(-1) + normal.sum(-1)


def tanh_normal_log_prob_bounded(action: Tensor, loc: Tensor, scale: Tensor, bounds: TanhBounds) -> Tensor:
    """:func:`tanh_normal_log_prob` with the bounds precomputed."""
    limit = 1.0 - torch.finfo(action.dtype).resolution
    pre_tanh = ((action - bounds.middle) / bounds.half_range).clamp(-limit, limit).atanh()
    return tanh_normal_log_prob_pre_tanh(pre_tanh, loc, scale, bounds.log_half_range)


def tanh_normal_log_prob(action: Tensor, loc: Tensor, scale: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """``TanhNormal(loc, scale, low=low, high=high).log_prob(action)`` ``[*]``, written out: the action
    mapped back through the bounds and TorchRL's safe atanh (clamped to ±(1 − the dtype's resolution)),
    then :func:`tanh_normal_log_prob_pre_tanh`."""
    return tanh_normal_log_prob_bounded(action, loc, scale, TanhBounds(low, high))


def tanh_normal_draw(loc: Tensor, scale: Tensor, bounds: TanhBounds) -> tuple[Tensor, Tensor]:
    """One reparameterised draw and its log-probability, as ``TanhNormal.rsample_and_log_prob`` makes
    them: the Normal's draw (the same generator calls, so the same values under a seed), its safe tanh
    mapped onto the bounds, and the log-density of that pre-tanh value. ``(action [*, act], log_prob
    [*])``."""
    pre_tanh = loc + torch.empty_like(loc).normal_() * scale
    action = bounds.middle + bounds.half_range * safe_tanh(pre_tanh)
    return action, tanh_normal_log_prob_pre_tanh(pre_tanh, loc, scale, bounds.log_half_range)


def tanh_normal_deterministic(loc: Tensor, bounds: TanhBounds) -> Tensor:
    """``TanhNormal.deterministic_sample``: the Normal's mean through the safe tanh and the bounds."""
    return bounds.middle + bounds.half_range * safe_tanh(loc)
