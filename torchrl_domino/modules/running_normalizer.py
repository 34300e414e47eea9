"""Per-feature normalisation from running statistics, merged batch by batch (saved with the state_dict)."""

from __future__ import annotations

import torch
from torch import Tensor

from torchrl_domino.modules.normalizer import Normalizer


class RunningNormalizer(Normalizer):
    """``clip((x − mean) / std, ±clip)`` per feature, with ``mean``/``std`` merged over every batch given
    to :meth:`update` (Chan et al.'s parallel mean/variance: each batch counts by its rows).

    This is the running observation normalisation common to PPO implementations (baselines'
    ``VecNormalize``; App. D.2 does not say whether the paper's PPO had it), kept inside the policy
    rather than in the env as TorchRL's ``VecNormV2`` keeps it: so the statistics travel with the
    actor's and the critic's ``state_dict`` into the checkpoint, the evaluation env and
    ``torchrl_domino.analysis.analyze``, and they change only when the trainer calls :meth:`update`, between
    iterations, never during a rollout.

    Before the first :meth:`update` it is the identity (``mean = 0``, ``std = 1``).

    Args:
        size: number of features (the last dim of the inputs).
        clip: normalised values are clipped to ``[−clip, clip]`` (10, as ``VecNormalize``); ``None``: not.
        min_std: stds below this are replaced by 1 (a constant feature stays finite).
    """

    def __init__(self, size: int, clip: float | None = 10.0, min_std: float = 1e-6) -> None:
        super().__init__(size, min_std)
        self.clip = clip
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("running_mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("running_var", torch.ones(size, dtype=torch.float64))

    @torch.no_grad()
    def update(self, data: Tensor) -> RunningNormalizer:
        """Merges the rows of ``data`` ``[..., size]`` into the statistics; ``mean``/``std`` follow."""
        if data.shape[-1] != self.size:
            raise ValueError(f"RunningNormalizer of size {self.size} got data of shape {tuple(data.shape)}")
        rows = data.reshape(-1, self.size).to(torch.float64)
        if rows.shape[0] == 0:
            return self
        batch_count = float(rows.shape[0])
        batch_mean = rows.mean(0)
        batch_var = rows.var(0, correction=0)
        total = self.count + batch_count
        delta = batch_mean - self.running_mean
        merged_m2 = (
            self.running_var * self.count
            + batch_var * batch_count
            + delta.square() * self.count * batch_count / total
        )
        self.running_mean.add_(delta * batch_count / total)
        self.running_var.copy_(merged_m2 / total)
        self.count.copy_(total)
        std = self.running_var.sqrt()
        std = torch.where(std < self.min_std, torch.ones_like(std), std)
        self.mean.copy_(self.running_mean.to(self.mean.dtype))
        self.std.copy_(std.to(self.std.dtype))
        return self

    def forward(self, x: Tensor) -> Tensor:
        normalised = super().forward(x)
        return normalised if self.clip is None else normalised.clamp(-self.clip, self.clip)

    def extra_repr(self) -> str:
        return f"size={self.size}, clip={self.clip}"
