"""The cross-entropy method over action sequences, with no model and no tensordict (as mbrl-lib's
``CEMOptimizer``): an objective scores candidate sequences, the sampling distribution is refitted to the
elites."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

Objective = Callable[[Tensor], Tensor]
NoiseSampler = Callable[[torch.Size, Tensor], Tensor]


def truncated_normal(shape: torch.Size, like: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Standard normal truncated to [−2, 2] (so samples stay within 2σ of the mean), on ``like``'s device.

    Inverse-CDF sampling: ``z = √2·erfinv(u)`` with ``u`` uniform on ``[erf(−√2), erf(√2)]``. It is exact
    and one pass, and cheaper than ``torch.nn.init.trunc_normal_`` (docs/performance.md).
    """
    bound = math.erf(2.0 / math.sqrt(2.0))
    device = generator.device if generator is not None else like.device
    uniform = torch.rand(shape, device=device, generator=generator)
    noise = uniform.mul_(2 * bound).sub_(bound).erfinv_().mul_(math.sqrt(2.0))
    return noise.to(like.device)


def cem_optimize(
    objective: Objective,
    mean: Tensor,
    var: Tensor | float,
    low: Tensor,
    high: Tensor,
    population: int,
    num_elites: int,
    iterations: int,
    momentum: float = 0.1,
    generator: torch.Generator | None = None,
    sample_noise: NoiseSampler | None = None,
) -> Tensor:
    """CEM from ``mean [B, T, a]``: returns the final mean ``[B, T, a]``.

    Each of ``iterations`` rounds draws ``population`` candidates ``[B, population, T, a]`` from a
    truncated normal around ``mean`` (σ capped so that mean ± 2σ stays inside ``[low, high]``, then
    clamped to it), scores them with ``objective(candidates) -> [B, population]`` (higher is better), and
    moves mean and variance towards the ``num_elites`` best: ``new = α·old + (1 − α)·elite statistic``
    with ``α = momentum``. ``sample_noise(shape, like)`` replaces the truncated normal (default: drawn
    from ``generator``).
    """
    if sample_noise is None:

        def sample_noise(shape: torch.Size, like: Tensor) -> Tensor:
            return truncated_normal(shape, like, generator)

    var = torch.full_like(mean, var) if not isinstance(var, Tensor) else var
    batch = mean.shape[0]
    for _ in range(iterations):
        room = torch.minimum(mean - low, high - mean).clamp_min(0) / 2
        std = torch.minimum(var, room.pow(2)).sqrt()
        noise = sample_noise(torch.Size((batch, population, *mean.shape[1:])), mean)
        candidates = (mean[:, None] + std[:, None] * noise).clamp(low, high)
        returns = objective(candidates)
        elite_index = returns.topk(num_elites, dim=1).indices  # [B, num_elites]
        elites = candidates.gather(1, elite_index[..., None, None].expand(-1, -1, *mean.shape[1:]))
        mean = momentum * mean + (1 - momentum) * elites.mean(1)
        var = momentum * var + (1 - momentum) * elites.var(1, correction=0)
    return mean
