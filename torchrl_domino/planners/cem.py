"""A batched cross-entropy-method MPC planner with adaptive head selection (paper Sec. 4.3, App. D.1, D.4).

Every action is planned through the learned contextual dynamics: candidate action sequences are drawn
from a truncated normal, rolled out through ``f_ϕ`` under the context ``c = g_φ(τ*)``, scored with the
env's ``reward_fn``, and the sampling distribution is refitted to the elites (CEM). The action is the
first step of the final *mean*; the rest of the mean warm-starts the next call.

Why not ``torchrl.modules.CEMPlanner``: it restarts from mean 0 / std 1 on every call (no warm start, no
momentum, no truncated sampling, no minimum std), steps through ``EnvBase.step`` in Python for every
horizon step and iteration, ignores terminations, and knows nothing of contexts, heads or particles.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor

from torchrl_domino import keys
from torchrl_domino._checks import as_compute_dtype, check_positive_ints
from torchrl_domino.modules import ContextEncoder, ContextualDynamics, encode_context
from torchrl_domino.modules.folded_dynamics import FoldedDynamics
from torchrl_domino.transitions import split_transitions

RewardFn = Callable[[Tensor, Tensor, Tensor], Tensor]
DoneFn = Callable[[Tensor], Tensor]


class _FoldedStep:
    """``(state, action) [B, P, R, ·] -> [B, P, R, o]`` through a :class:`FoldedDynamics`."""

    def __init__(self, folded: FoldedDynamics) -> None:
        self.folded = folded

    def __call__(self, state: Tensor, action: Tensor) -> Tensor:
        return self.folded(state.flatten(1, 2), action.flatten(1, 2)).view_as(state)


class CEMPlanner(TensorDictModuleBase):
    """CEM model-predictive control through a :class:`ContextualDynamics`, as a TorchRL policy.

    Reads ``observation`` ``[*B, o]``, ``history`` ``[*B, H, D]`` and ``history_mask`` ``[*B, H]`` (and
    ``context`` ``[*B, N, m]`` when present, else it encodes it with ``context_encoder``); writes
    ``action`` ``[*B, a]``. A TorchRL ``Collector`` takes it as its policy directly.

    Args:
        dynamics: the learned model (anything with ``predict_delta``, ``num_heads``, ``ensemble_size``).
        reward_fn: ``r(obs, action, next_obs)``, batched (``ConfounderSampler.reward_fn``, the env's).
        action_low, action_high: ``[a]`` bounds; actions never leave them.
        context_encoder: encodes ``history`` when the tensordict has no ``context``.
        done_fn: ``done(next_obs)``; reward stops accruing after a predicted termination.
        horizon, population, num_elites, iterations: CEM sizes (paper/prior code: 30, 200, 50, 5).
        momentum: α in ``new = α·old + (1 − α)·elite statistic``, on mean and variance (0.1).
        init_var: the sampling variance at the start of every call (0.25).
        num_particles: trajectories per candidate; particle ``r`` follows ensemble member
            ``r mod E`` and samples from its Gaussian (trajectory sampling, PETS/T-MCL). Default: 20
            with an ensemble, else 1 (the mean prediction, deterministic).
        adaptive: pick, per env, the head with the lowest squared error over the last
            ``adaptive_window`` real transitions of ``history`` (T-MCL); a random head when there is no
            history yet. ``False`` plans with the mean of the heads.
        adaptive_window: ``N`` past transitions for the head choice (default: all of ``history``).
        compute_dtype: e.g. ``torch.bfloat16`` to run the rollouts under autocast (faster matmuls on
            CPUs with AVX-512 BF16); ``None`` keeps the model's dtype.
        generator: a ``torch.Generator`` for the sampling, for repeatable plans.

    Per-env state: the warm-start mean ``[B, horizon, a]`` lives in the module, indexed by env; an env
    whose ``history_mask`` is all False (the first step of an episode, also after a partial reset) starts
    again from the middle of the bounds. Call :meth:`reset_plans` to forget every plan.
    """

    def __init__(
        self,
        dynamics: ContextualDynamics,
        reward_fn: RewardFn,
        action_low: Tensor,
        action_high: Tensor,
        context_encoder: ContextEncoder | None = None,
        done_fn: DoneFn | None = None,
        horizon: int = 30,
        population: int = 200,
        num_elites: int = 50,
        iterations: int = 5,
        momentum: float = 0.1,
        init_var: float = 0.25,
        num_particles: int | None = None,
        adaptive: bool = True,
        adaptive_window: int | None = None,
        compute_dtype: torch.dtype | str | None = None,
        generator: torch.Generator | None = None,
        observation_key: NestedKey = keys.OBSERVATION,
        history_key: NestedKey = keys.HISTORY,
        mask_key: NestedKey = keys.HISTORY_MASK,
        context_key: NestedKey = keys.CONTEXT,
        action_key: NestedKey = keys.ACTION,
    ) -> None:
        super().__init__()
        check_positive_ints(
            horizon=horizon, population=population, num_elites=num_elites, iterations=iterations
        )
        if num_elites > population:
            raise ValueError(f"num_elites={num_elites} must be <= population={population}")
        if not 0.0 <= momentum < 1.0:
            raise ValueError(f"momentum={momentum} must be in [0, 1)")
        low, high = torch.as_tensor(action_low).float(), torch.as_tensor(action_high).float()
        if low.shape != high.shape or not bool((low < high).all()):
            raise ValueError(f"action bounds must have one shape and low < high; got {low} and {high}")
        if not callable(reward_fn):
            raise ValueError(
                f"reward_fn={reward_fn!r} is not callable; the planner needs the env's exact reward "
                "r(obs, action, next_obs) (an env without one, such as make_confounded's default, is for PPO)"
            )
        self.dynamics = dynamics
        self.reward_fn = reward_fn
        self.context_encoder = context_encoder
        self.done_fn = done_fn
        self.horizon, self.population, self.num_elites, self.iterations = (
            horizon,
            population,
            num_elites,
            iterations,
        )
        self.momentum, self.init_var = momentum, init_var
        ensemble_size = getattr(dynamics, "ensemble_size", 1)
        self.num_particles = num_particles or (20 if ensemble_size > 1 else 1)
        self.adaptive, self.adaptive_window = adaptive, adaptive_window
        self.compute_dtype = as_compute_dtype(compute_dtype)
        self.generator = generator
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        self.observation_key, self.history_key, self.mask_key = observation_key, history_key, mask_key
        self.context_key, self.action_key = context_key, action_key
        self.in_keys = [observation_key, history_key, mask_key]
        self.out_keys = [action_key]
        self._plan_mean: Tensor | None = None

    # -- per-env warm start ----------------------------------------------------------------------
    def reset_plans(self) -> None:
        """Forgets every env's warm-start plan."""
        self._plan_mean = None

    def _initial_mean(self, batch: int, new_episode: Tensor) -> Tensor:
        middle = ((self.action_low + self.action_high) / 2).expand(batch, self.horizon, -1)
        if self._plan_mean is None or self._plan_mean.shape[0] != batch:
            return middle.clone()
        return torch.where(new_episode[:, None, None], middle, self._plan_mean)

    def _store_plan(self, mean: Tensor) -> None:
        """Shifts the final mean by one step for the next call; the new last step is the middle."""
        middle = ((self.action_low + self.action_high) / 2).expand(mean.shape[0], 1, -1)
        self._plan_mean = torch.cat([mean[:, 1:], middle], dim=1).detach()

    # -- the model ---------------------------------------------------------------------------------
    def _delta(self, state: Tensor, action: Tensor, context: Tensor | None) -> tuple[Tensor, Tensor]:
        return self.dynamics.predict_delta(state, action, context)

    @torch.no_grad()
    def select_heads(self, history: Tensor, mask: Tensor, context: Tensor | None) -> Tensor:
        """Per env, the head with the lowest squared error of its predicted ``s' − s`` over the last
        ``adaptive_window`` valid transitions of ``history`` (Appendix D.4); a random head where there
        is no valid transition. ``history`` ``[B, H, 2·o + a]``, ``mask`` ``[B, H]`` -> ``[B]`` (long)."""
        window = self.adaptive_window or history.shape[-2]
        history, mask = history[:, -window:], mask[:, -window:]
        state, action, delta = split_transitions(history, act_dim=self.action_low.shape[0])
        if context is not None:
            context = context.unsqueeze(1)
        predicted, _ = self._delta(state, action, context)  # [B, W, E, K, o]
        error = (predicted - delta[..., None, None, :]).pow(2).sum(-1).mean(-2)  # [B, W, K]
        error = (error * mask[..., None]).sum(1)  # [B, K]
        best = error.argmin(-1)
        random = torch.randint(
            error.shape[-1], best.shape, generator=self.generator, device=self._generator_device(best)
        ).to(best.device)
        return torch.where(mask.any(-1), best, random)

    def _generator_device(self, like: Tensor) -> torch.device:
        return self.generator.device if self.generator is not None else like.device

    def _pick(self, delta: Tensor, heads: Tensor | None) -> Tensor:
        """``[B, P, R, E, K, o]`` -> ``[B, P, R, o]``: particle r's member, the env's head."""
        num_members = delta.shape[-3]
        if num_members == 1:
            delta = delta.squeeze(-3)
        else:
            member = torch.arange(self.num_particles, device=delta.device) % num_members
            index = member.view(1, 1, -1, 1, 1, 1).expand(*delta.shape[:3], 1, *delta.shape[-2:])
            delta = delta.gather(-3, index).squeeze(-3)
        if heads is None:
            return delta.mean(-2)
        index = heads.view(-1, 1, 1, 1, 1).expand(*delta.shape[:3], 1, delta.shape[-1])
        return delta.gather(-2, index).squeeze(-2)

    def _step_fn(
        self, context: Tensor | None, heads: Tensor | None, batch: int
    ) -> Callable[[Tensor, Tensor], Tensor]:
        """The one-step model for this call: ``(state, action) [B, P, R, ·] -> s' − s [B, P, R, o]``.

        A single-member ``ContextualDynamics`` with one deterministic particle gets the folded fast path
        (:class:`FoldedDynamics`: normalisers, context and head choice folded into the weights, and
        ``compute_dtype`` matmuls); anything else (ensembles, sampled particles, stand-in models) runs
        through ``predict_delta``.
        """
        if (
            isinstance(self.dynamics, ContextualDynamics)
            and self.dynamics.ensemble_size == 1
            and self.num_particles == 1
        ):
            return _FoldedStep(
                FoldedDynamics(self.dynamics, context, heads, batch, self.compute_dtype or torch.float32)
            )
        if context is not None:
            context = context[:, None, None]  # [B, 1, 1, N, m], broadcast by the model

        def generic(state: Tensor, action: Tensor) -> Tensor:
            mean, var = self._delta(state, action, context)
            delta = self._pick(mean, heads)
            if self.num_particles > 1:  # trajectory sampling: each particle samples its Gaussian
                noise = torch.randn(
                    delta.shape, generator=self.generator, device=self._generator_device(delta)
                )
                delta = delta + self._pick(var, heads).sqrt() * noise.to(delta.device, delta.dtype)
            return delta

        return generic

    def _returns(self, obs: Tensor, step_fn: Callable[[Tensor, Tensor], Tensor], actions: Tensor) -> Tensor:
        """Mean return over particles of each candidate: ``actions [B, P, T, a] -> [B, P]``."""
        batch, population = actions.shape[:2]
        particles = self.num_particles
        state = obs[:, None, None, :].expand(batch, population, particles, obs.shape[-1])
        total = state.new_zeros(batch, population, particles)
        alive = torch.ones_like(total, dtype=torch.bool)
        for t in range(actions.shape[2]):
            action = actions[:, :, None, t].expand(batch, population, particles, actions.shape[-1])
            next_state = state + step_fn(state, action)
            reward = self.reward_fn(state, action, next_state)
            total = total + (reward * alive if self.done_fn is not None else reward)
            if self.done_fn is not None:
                alive = alive & ~self.done_fn(next_state)
            state = next_state
        return total.mean(-1)

    # -- CEM ----------------------------------------------------------------------------------------
    def _sample_noise(self, shape: torch.Size, like: Tensor) -> Tensor:
        """Standard normal truncated to [−2, 2] (so samples stay within 2σ of the mean).

        Inverse-CDF sampling: ``z = √2·erfinv(u)`` with ``u`` uniform on ``[erf(−√2), erf(√2)]``. It is
        exact and one pass; ``torch.nn.init.trunc_normal_`` costs several times more here (about a
        fifth of a planning call).
        """
        bound = math.erf(2.0 / math.sqrt(2.0))
        uniform = torch.rand(shape, device=self._generator_device(like), generator=self.generator)
        noise = uniform.mul_(2 * bound).sub_(bound).erfinv_().mul_(math.sqrt(2.0))
        return noise.to(like.device)

    def plan(self, obs: Tensor, context: Tensor | None, heads: Tensor | None, mean: Tensor) -> Tensor:
        """Runs the CEM iterations from ``mean [B, T, a]``; returns the final mean ``[B, T, a]``."""
        low, high = self.action_low, self.action_high
        var = torch.full_like(mean, self.init_var)
        batch = mean.shape[0]
        step_fn = self._step_fn(context, heads, batch)
        # The folded fast path casts its own weights; only the generic path needs autocast.
        autocast = (
            torch.autocast(obs.device.type, dtype=self.compute_dtype)
            if self.compute_dtype is not None and not isinstance(step_fn, _FoldedStep)
            else contextlib.nullcontext()
        )
        for _ in range(self.iterations):
            # Cap the variance so that mean ± 2σ stays inside the bounds.
            room = torch.minimum(mean - low, high - mean).clamp_min(0) / 2
            std = torch.minimum(var, room.pow(2)).sqrt()
            noise = self._sample_noise(torch.Size((batch, self.population, *mean.shape[1:])), mean)
            candidates = (mean[:, None] + std[:, None] * noise).clamp(low, high)
            with autocast:
                returns = self._returns(obs, step_fn, candidates).float()
            elite_index = returns.topk(self.num_elites, dim=1).indices  # [B, num_elites]
            elites = candidates.gather(1, elite_index[..., None, None].expand(-1, -1, *mean.shape[1:]))
            alpha = self.momentum
            mean = alpha * mean + (1 - alpha) * elites.mean(1)
            var = alpha * var + (1 - alpha) * elites.var(1, correction=0)
        return mean

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.observation_key)
        batch_shape = obs.shape[:-1]
        obs = obs.reshape(-1, obs.shape[-1])
        history = tensordict.get(self.history_key)
        history = history.reshape(-1, *history.shape[-2:])
        mask = tensordict.get(self.mask_key).reshape(-1, history.shape[-2])
        context = tensordict.get(self.context_key, None)
        if context is None and self.context_encoder is not None:
            context = encode_context(self.context_encoder, tensordict, self.history_key, self.mask_key)
        if context is not None:
            context = context.reshape(-1, *context.shape[-2:])
        heads = self.select_heads(history, mask, context) if self.adaptive else None
        mean = self._initial_mean(obs.shape[0], new_episode=~mask.any(-1))
        mean = self.plan(obs, context, heads, mean)
        self._store_plan(mean)
        action = mean[:, 0].to(obs.dtype)
        tensordict.set(self.action_key, action.reshape(*batch_shape, action.shape[-1]))
        return tensordict
