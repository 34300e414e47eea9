"""The cross-entropy method over action sequences, with no model and no tensordict (as mbrl-lib's
``CEMOptimizer``): an objective scores candidate sequences, the sampling distribution is refitted to the
elites."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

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


def colored_noise(
    beta: float,
    shape: torch.Size,
    generator: torch.Generator | None = None,
    device: torch.device | None = None,
) -> Tensor:
    """Gaussian noise ``[*, T, a]`` whose power spectrum along ``T`` falls as ``1 / f^β``.

    β = 0 is white noise; larger β correlates neighbouring steps (iCEM's colored noise, β ≈ 2–2.5 on
    MuJoCo). The algorithm of Timmer & König (1995), as iCEM's and mbrl-lib's ``powerlaw_psd_gaussian``:
    Gaussian Fourier coefficients scaled by ``f^(−β/2)`` (frequencies below ``1/T`` cut off at ``1/T``),
    an inverse real FFT, and the theoretical standard deviation divided out. That normalisation leaves
    the mean's term out, so the standard deviation is a little above 1 (at T = 30: 1.03 for β = 0, 1.15
    for β = 2), as in the reference implementations.
    """
    *lead, steps, dim = shape
    freqs = torch.fft.rfftfreq(steps, device=device)
    freqs[0] = 1.0 / steps
    scale = freqs.pow(-beta / 2.0)
    tail = scale[1:].clone()
    tail[-1] *= (1 + steps % 2) / 2.0  # the Nyquist frequency counts once for even T
    sigma = 2 * tail.pow(2).sum().sqrt() / steps
    coeff_shape = (*lead, dim, freqs.shape[0])
    gen_device = generator.device if generator is not None else device
    real = torch.randn(coeff_shape, generator=generator, device=gen_device).to(device) * scale
    imag = torch.randn(coeff_shape, generator=generator, device=gen_device).to(device) * scale
    imag[..., 0] = 0.0  # the mean is real
    real[..., 0] *= math.sqrt(2.0)
    if steps % 2 == 0:
        imag[..., -1] = 0.0  # so is the Nyquist term
        real[..., -1] *= math.sqrt(2.0)
    noise = torch.fft.irfft(torch.complex(real, imag), n=steps) / sigma
    return noise.transpose(-1, -2)  # [*, a, T] -> [*, T, a]


def icem_population(population: int, num_elites: int, decay: float, iteration: int) -> int:
    """iCEM's decaying population: ``max(⌈population · decay^−i⌉, 2 · num_elites)`` at iteration ``i``."""
    return max(math.ceil(population * decay**-iteration), 2 * num_elites)


OPTIMIZERS = ("cem", "icem")


def check_optimizer(optimizer: str) -> None:
    if optimizer not in OPTIMIZERS:
        allowed = ", ".join(OPTIMIZERS)
        raise ValueError(f"planner.optimizer={optimizer!r} is not allowed; choose one of {allowed}")


def check_noise_beta(noise_beta: float) -> None:
    if not 0.0 <= noise_beta <= 5.0:
        raise ValueError(f"planner.noise_beta={noise_beta} must be in [0, 5] (0: white noise; iCEM: 2-2.5)")


def check_keep_elite_frac(keep_elite_frac: float) -> None:
    if not 0.0 <= keep_elite_frac <= 1.0:
        raise ValueError(f"planner.keep_elite_frac={keep_elite_frac} must be in [0, 1]")


def check_population_decay(population_decay: float) -> None:
    if population_decay < 1.0:
        raise ValueError(f"planner.population_decay={population_decay} must be >= 1 (1: no decay)")


def check_icem(optimizer: str, noise_beta: float, keep_elite_frac: float, population_decay: float) -> None:
    """One-line errors for an unknown optimiser or an iCEM knob out of its range."""
    check_optimizer(optimizer)
    check_noise_beta(noise_beta)
    check_keep_elite_frac(keep_elite_frac)
    check_population_decay(population_decay)


def icem_evaluations(
    population: int,
    num_elites: int,
    iterations: int,
    decay: float,
    keep_elite_frac: float,
    horizon: int,
    particles: int = 1,
) -> int:
    """Model evaluations of one iCEM call once it carries elites: every iteration's candidates (the
    decayed population, the kept elites, and the mean in the last), × horizon × particles."""
    keep = math.ceil(keep_elite_frac * num_elites)
    candidates = sum(icem_population(population, num_elites, decay, i) + keep for i in range(iterations))
    return (candidates + 1) * horizon * particles


class PlanResult(NamedTuple):
    """What one optimiser call leaves: ``solution [B, T, a]`` (the sequence to act on), ``mean [B, T, a]``
    (the sampling mean, for the warm start) and iCEM's ``elites [B, num_elites, T, a]`` (the last
    iteration's; ``None`` from CEM)."""

    solution: Tensor
    mean: Tensor
    elites: Tensor | None


def icem_optimize(
    objective: Objective,
    mean: Tensor,
    var: Tensor | float,
    low: Tensor,
    high: Tensor,
    population: int,
    num_elites: int,
    iterations: int,
    momentum: float = 0.1,
    noise_beta: float = 2.0,
    keep_elite_frac: float = 0.3,
    population_decay: float = 1.25,
    keep_best: bool = True,
    carried_elites: Tensor | None = None,
    carried: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> PlanResult:
    """iCEM (Pinneri et al., CoRL 2020) from ``mean [B, T, a]``: CEM with

    * colored noise (:func:`colored_noise`, exponent ``noise_beta``) clipped to ``[low, high]``;
    * a population of :func:`icem_population` candidates at iteration ``i`` (``population_decay`` γ);
    * memory: ``⌈keep_elite_frac · num_elites⌉`` of the previous iteration's elites join the next
      iteration's candidates; in the first iteration they come from ``carried_elites
      [B, num_elites, T, a]``, the previous call's elites shifted by one step by the caller (their last
      step is drawn anew from the first distribution), for the envs where ``carried [B]`` is True;
    * the mean itself as a candidate in the last iteration;
    * ``keep_best``: the solution is the best candidate seen over all iterations (else the final mean).

    Mean and variance move towards the elites with momentum as in :func:`cem_optimize`. Every draw comes
    from ``generator``, so a call is repeatable for one seed.
    """
    var = torch.full_like(mean, var) if not isinstance(var, Tensor) else var
    batch, shape = mean.shape[0], mean.shape[1:]
    keep = math.ceil(keep_elite_frac * num_elites)
    best_value = torch.full((batch,), -math.inf, device=mean.device)
    best = mean.clone()
    elites = None
    device = mean.device

    def draw(count: int) -> Tensor:
        noise = colored_noise(noise_beta, torch.Size((batch, count, *shape)), generator, device)
        return (mean[:, None] + var.sqrt()[:, None] * noise).clamp(low, high)

    def pick(source: Tensor) -> Tensor:  # ``keep`` of ``source [B, n, T, a]``, at random
        gen_device = generator.device if generator is not None else device
        index = torch.rand(source.shape[:2], generator=generator, device=gen_device).to(device)
        index = index.argsort(1)[:, :keep]
        return source.gather(1, index[..., None, None].expand(-1, -1, *shape))

    for i in range(iterations):
        parts = [draw(icem_population(population, num_elites, population_decay, i))]
        if i == 0 and carried_elites is not None and keep > 0:
            kept = pick(carried_elites)
            last = draw(keep)[:, :, -1:]  # the step shifted in: from this iteration's distribution
            kept = torch.cat([kept[:, :, :-1], last], dim=2)
            if carried is not None:  # an env that starts an episode has no elites: fresh draws instead
                kept = torch.where(carried[:, None, None, None], kept, draw(keep))
            parts.append(kept)
        elif i > 0 and keep > 0:
            parts.append(pick(elites))
        if i == iterations - 1:
            parts.append(mean[:, None])
        candidates = torch.cat(parts, dim=1)
        returns = objective(candidates)
        top = returns.topk(num_elites, dim=1)
        elites = candidates.gather(1, top.indices[..., None, None].expand(-1, -1, *shape))
        improved = top.values[:, 0] > best_value
        best = torch.where(improved[:, None, None], elites[:, 0], best)
        best_value = torch.where(improved, top.values[:, 0], best_value)
        mean = momentum * mean + (1 - momentum) * elites.mean(1)
        var = momentum * var + (1 - momentum) * elites.var(1, correction=0)
    return PlanResult(best if keep_best else mean, mean, elites)
