"""PPO with an adaptive KL penalty whose coefficient changes once per iteration (Algorithm 2).

The paper's Algorithm 2 (Appendix D.2) maximises ``E[r_t(θ) Â_t] − λ·KL[π_old | π_θ]`` for M updates,
then, once per iteration, multiplies λ by α when the KL exceeds β_high·KL_target and divides it by α
when the KL is under β_low·KL_target (the rule of Schulman et al. 2017, Sec. 4).

Why not TorchRL's :class:`~torchrl.objectives.KLPENPPOLoss` as it is: it adapts its ``beta`` (our λ)
inside every ``forward``, on one minibatch's KL. With 8 epochs × 4 minibatches that is 32 adaptations
per iteration, and a run of small KLs halves ``beta`` until float32 underflows to exactly ``0.0``, from
which doubling never recovers; the penalty is then gone and the unclipped ratio objective diverges
(docs/results.md, "What went wrong first", has the measured runs). This subclass keeps TorchRL's
surrogate, KL estimate, entropy and critic terms and only moves the adaptation to where Algorithm 2
puts it.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.objectives import KLPENPPOLoss


class IterationKLPENPPOLoss(KLPENPPOLoss):
    """:class:`~torchrl.objectives.KLPENPPOLoss` with λ (``beta``) adapted by :meth:`adapt_beta` only.

    ``forward`` is TorchRL's, with ``beta`` left as it was: call :meth:`adapt_beta` with the iteration's
    KL[π_old | π_θ] after the iteration's updates.

    Args:
        *args, **kwargs: those of :class:`~torchrl.objectives.KLPENPPOLoss` (``dtarg`` is KL_target, 0.01;
            ``increment`` and ``decrement`` are α and 1/α, 2 and 0.5; ``beta`` is the first λ, 1).
        beta_min, beta_max: λ stays in this range, so a long run of small (or large) KLs can always be
            undone; the paper gives no bounds, and inside them the rule is unchanged.
    """

    def __init__(self, *args: Any, beta_min: float = 1e-4, beta_max: float = 1e4, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if not 0.0 < beta_min <= beta_max:
            raise ValueError(f"need 0 < beta_min <= beta_max; got beta_min={beta_min}, beta_max={beta_max}")
        self.beta_min, self.beta_max = beta_min, beta_max

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        beta = self.beta.detach().clone()
        out = super().forward(tensordict)
        self.beta.data.copy_(beta)  # undo the per-minibatch adaptation of the parent
        return out

    @torch.no_grad()
    def adapt_beta(self, kl: float) -> float:
        """λ ← α·λ if ``kl`` > 1.5·KL_target, λ/α if ``kl`` < KL_target/1.5; returns the new λ."""
        if kl > self.dtarg * 1.5:
            self.beta.mul_(self.increment)
        elif kl < self.dtarg / 1.5:
            self.beta.mul_(self.decrement)
        self.beta.clamp_(self.beta_min, self.beta_max)
        return float(self.beta)
