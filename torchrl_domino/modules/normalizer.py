"""Per-feature normalisation from data statistics, stored as buffers (saved with the state_dict)."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class Normalizer(nn.Module):
    """``(x − mean) / std`` per feature, with ``mean``/``std`` fitted on data.

    TorchRL's ``ObservationNorm``/``VecNorm`` are env transforms; a model needs its statistics inside
    the module, so that they travel with its ``state_dict`` and apply to imagined (planned) inputs too.

    A feature with (near-)zero variance gets ``std = 1`` (as PETS/T-MCL do), so a constant input — a
    masked slot, an unused action dimension — never produces NaN or huge values.

    Args:
        size: number of features (the last dim of the inputs).
        min_std: stds below this are replaced by 1.
    """

    def __init__(self, size: int, min_std: float = 1e-6) -> None:
        super().__init__()
        self.size = size
        self.min_std = min_std
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("std", torch.ones(size))

    @torch.no_grad()
    def fit(self, data: Tensor, mask: Tensor | None = None) -> Normalizer:
        """Fits on ``data`` ``[..., size]``; ``mask`` ``[...]`` (bool) selects the rows that count."""
        if data.shape[-1] != self.size:
            raise ValueError(f"Normalizer of size {self.size} got data of shape {tuple(data.shape)}")
        rows = data.reshape(-1, self.size)
        if mask is not None:
            rows = rows[mask.reshape(-1)]
        if rows.shape[0] == 0:
            raise ValueError("Normalizer.fit got no rows to fit on (empty data or an all-False mask)")
        mean = rows.mean(0)
        std = rows.std(0, correction=0) if rows.shape[0] > 1 else torch.ones_like(mean)
        std = torch.where(std < self.min_std, torch.ones_like(std), std)
        self.mean.copy_(mean)
        self.std.copy_(std)
        return self

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean) / self.std

    def inverse(self, y: Tensor) -> Tensor:
        return y * self.std + self.mean

    def extra_repr(self) -> str:
        return f"size={self.size}"
