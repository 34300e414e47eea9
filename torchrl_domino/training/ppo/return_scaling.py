"""PPO's reward scaling: rewards divided by the running std of the discounted return (the ``ret_rms`` of
baselines' ``VecNormalize``; "reward scaling" in Engstrom et al. 2020, *Implementation Matters in Deep
Policy Gradients*)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from torchrl_domino.modules.running_normalizer import RunningNormalizer


class ReturnScaler(nn.Module):
    """Scales the rewards an update learns from, never those an evaluation reports.

    Why: without it the critic regresses the raw discounted return (rewards down to −16 a step on
    Pendulum-m-l) with TorchRL's smooth-L1 value loss, whose gradient is bounded whatever the error. In
    the paper-budget Pendulum runs made without it, that loss started near 90 and took about half of the
    0.5M steps to fall to 10 (docs/results.md, "Why PPO could not use the oracle"): for that long the
    advantages rest on a critic far from the returns. Divided by the return's std, the targets are O(1).

    Why not TorchRL's ``VecNormV2`` or ``RewardScaling``: the first standardises the per-step reward
    (shifting it too, which changes what an episode's end is worth), the second needs the scale known
    in advance. The statistics here live in this module's buffers, saved with the trainer's checkpoint.

    The running return of each env is kept across the batches of one stretch between resume points and
    starts from zero with the envs' reset at each (:meth:`reset`), so a resumed run scales as the
    uninterrupted one does.

    Args:
        gamma: the discount of the running return (PPO's γ).
    """

    def __init__(self, gamma: float) -> None:
        super().__init__()
        self.gamma = gamma
        self.return_stats = RunningNormalizer(1, clip=None)
        self._running_return: Tensor | None = None

    def reset(self) -> None:
        """Forgets the envs' running returns (their episodes restart)."""
        self._running_return = None

    @property
    def scale(self) -> float:
        """The std the rewards are divided by (1 before the first batch)."""
        return float(self.return_stats.std[0])

    @torch.no_grad()
    def forward(self, reward: Tensor, done: Tensor) -> Tensor:
        """``reward``, ``done`` ``[W, T, 1]`` (envs × steps of one batch, ``done`` after each step) →
        ``reward`` divided by the return's std, its statistics first updated with this batch's returns."""
        running = self._running_return
        if running is None or running.shape != reward[..., 0, :].shape:
            running = torch.zeros_like(reward[..., 0, :])
        returns = []
        for step in range(reward.shape[-2]):
            running = running * self.gamma + reward[..., step, :]
            returns.append(running)
            running = torch.where(done[..., step, :], torch.zeros_like(running), running)
        self._running_return = running
        self.return_stats.update(torch.stack(returns, dim=-2))
        return reward / self.return_stats.std.to(reward.dtype)
