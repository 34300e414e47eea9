"""A batched cross-entropy-method MPC planner with adaptive head selection (paper Sec. 4.3, App. D.1, D.4).

Every action is planned through the learned contextual dynamics: candidate action sequences are drawn
from a truncated normal, rolled out through ``f_ϕ`` under the context ``c = g_φ(τ*)``, scored with the
env's ``reward_fn``, and the sampling distribution is refitted to the elites (CEM). The action is the
first step of the final *mean*; the rest of the mean warm-starts the next call.

The parts, as mbrl-lib splits ``CEMOptimizer``, ``TrajectoryOptimizer`` and the agent: the CEM itself
(:func:`~torchrl_domino.planners.optimizer.cem_optimize`, no model), the model rollout with the head
choice (:mod:`~torchrl_domino.planners.rollout`, shared with evaluation), and this policy module, which
holds the per-env warm start and calls the two. It is named ``ContextCEMPlanner`` (plans under the
inferred context) so that it does not shadow ``torchrl.modules.CEMPlanner``.

Why not ``torchrl.modules.CEMPlanner``: it restarts from mean 0 / std 1 on every call (no warm start, no
momentum, no truncated sampling, no minimum std), steps through ``EnvBase.step`` in Python for every
horizon step and iteration, ignores terminations, and knows nothing of contexts, heads or particles.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor

from torchrl_domino import keys
from torchrl_domino.modules import ContextEncoder, ContextualDynamics, encode_context
from torchrl_domino.planners.optimizer import (
    PlanResult,
    cem_optimize,
    check_icem,
    icem_evaluations,
    icem_optimize,
    truncated_normal,
)
from torchrl_domino.planners.rollout import (
    DoneFn,
    RewardFn,
    model_step,
    rollout_objective,
    select_heads,
)
from torchrl_domino.utils.checks import check_positive_floats, check_positive_ints
from torchrl_domino.utils.compute_dtype import module_device, resolve_compute_dtype


class ContextCEMPlanner(TensorDictModuleBase):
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
            ``r mod E`` only and samples from its Gaussian (trajectory sampling, PETS/T-MCL). Default:
            20 with an ensemble, else 1. One particle is deterministic: the mean prediction (over an
            ensemble, the members' mean).
        particle_noise: with ``num_particles > 1``, particles sample their member's Gaussian (True, TS);
            False: each follows its member's mean (``num_particles = E``: one per member).
        optimizer: ``"cem"`` (the paper's) or ``"icem"`` (Pinneri et al., CoRL 2020:
            :func:`~torchrl_domino.planners.optimizer.icem_optimize`); the sizes above are iCEM's first
            population, its elites and its iterations.
        noise_beta, keep_elite_frac, population_decay, keep_best: iCEM's colored-noise exponent β, the
            fraction ξ of elites carried into the next iteration (and, shifted, into the next call), the
            population decay γ, and whether the executed plan is the best sequence seen (else the final
            mean). Defaults: iCEM's (β = 2, ξ = 0.3, γ = 1.25, best). CEM ignores them.
        adaptive: pick, per env, the head with the lowest squared error over the last
            ``adaptive_window`` real transitions of ``history`` (T-MCL); a random head when there is no
            history yet. ``False`` plans with the mean of the heads.
        adaptive_window: ``N`` past transitions for the head choice (default: all of ``history``).
        compute_dtype: the rollouts' matmul dtype: ``"auto"`` (bfloat16 where the dynamics' device runs
            it natively, else float32: :mod:`torchrl_domino.utils.compute_dtype`), ``"bfloat16"`` /
            ``torch.bfloat16`` (autocast; emulated and much slower on a CPU without AVX512-BF16 or AMX,
            which warns once), ``"float32"`` or ``None`` (the model's float32). The choice and its reason
            are :attr:`compute_choice`.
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
        particle_noise: bool = True,
        optimizer: str = "cem",
        noise_beta: float = 2.0,
        keep_elite_frac: float = 0.3,
        population_decay: float = 1.25,
        keep_best: bool = True,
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
        check_positive_floats(init_var=init_var)
        check_icem(optimizer, noise_beta, keep_elite_frac, population_decay)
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
        self.particle_noise = particle_noise
        self.optimizer = optimizer
        self.noise_beta, self.keep_elite_frac = noise_beta, keep_elite_frac
        self.population_decay, self.keep_best = population_decay, keep_best
        self.adaptive, self.adaptive_window = adaptive, adaptive_window
        self.compute_choice = resolve_compute_dtype(compute_dtype, module_device(dynamics))
        self.generator = generator
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        self.observation_key, self.history_key, self.mask_key = observation_key, history_key, mask_key
        self.context_key, self.action_key = context_key, action_key
        self.in_keys = [observation_key, history_key, mask_key]
        # Without an encoder a contextual model's ``context`` comes from the tensordict: declare it.
        if (
            context_encoder is None
            and getattr(getattr(dynamics, "module", None), "context_mode", "none") != "none"
        ):
            self.in_keys.append(context_key)
        self.out_keys = [action_key]
        self._plan_mean: Tensor | None = None
        self._elites: Tensor | None = None  # iCEM's last elites per env, shifted: [B, num_elites, T, a]

    # -- per-env warm start ----------------------------------------------------------------------
    def reset_plans(self) -> None:
        """Forgets every env's warm-start plan (and iCEM's elites)."""
        self._plan_mean = None
        self._elites = None

    def _initial_mean(self, batch: int, new_episode: Tensor) -> Tensor:
        middle = ((self.action_low + self.action_high) / 2).expand(batch, self.horizon, -1)
        if self._plan_mean is None or self._plan_mean.shape[0] != batch:
            return middle.clone()
        return torch.where(new_episode[:, None, None], middle, self._plan_mean)

    def _store_plan(self, mean: Tensor, elites: Tensor | None = None) -> None:
        """Shifts the final mean (and iCEM's elites) by one step for the next call; the mean's new last
        step is the middle, the elites' is drawn anew by the next call."""
        middle = ((self.action_low + self.action_high) / 2).expand(mean.shape[0], 1, -1)
        self._plan_mean = torch.cat([mean[:, 1:], middle], dim=1).detach()
        if elites is not None:
            self._elites = elites.roll(-1, dims=2).detach()

    def _carried_elites(self, batch: int) -> Tensor | None:
        return self._elites if self._elites is not None and self._elites.shape[0] == batch else None

    # -- the model and the optimiser ---------------------------------------------------------------
    def select_heads(self, history: Tensor, mask: Tensor, context: Tensor | None) -> Tensor:
        """:func:`~torchrl_domino.planners.rollout.select_heads` with this planner's model, window and
        generator: ``history`` ``[B, H, 2·o + a]``, ``mask`` ``[B, H]`` -> ``[B]`` (long). Evaluation
        scores predictions with this same choice."""
        return select_heads(
            self.dynamics,
            history,
            mask,
            context,
            act_dim=self.action_low.shape[0],
            window=self.adaptive_window,
            generator=self.generator,
        )

    def _sample_noise(self, shape: torch.Size, like: Tensor) -> Tensor:
        return truncated_normal(shape, like, self.generator)

    def objective(
        self, obs: Tensor, context: Tensor | None, heads: Tensor | None
    ) -> Callable[[Tensor], Tensor]:
        """What this planner maximises from ``obs [B, o]``: candidate plans ``[B, N, T', a]`` (any
        ``T' <= horizon``) -> their predicted returns ``[B, N]`` (float32), through this planner's model,
        context, head choice, particles and compute dtype. :mod:`~torchrl_domino.analysis.plan_ranking`
        scores candidates with it as the optimiser does."""
        compute_dtype = self.compute_choice.autocast_dtype  # None: float32, no autocast
        step_fn = model_step(
            self.dynamics,
            context,
            heads,
            obs.shape[0],
            self.num_particles,
            compute_dtype,
            self.generator,
            self.particle_noise,
        )
        return rollout_objective(
            obs, step_fn, self.reward_fn, self.done_fn, self.num_particles, compute_dtype
        )

    def plan(
        self,
        obs: Tensor,
        context: Tensor | None,
        heads: Tensor | None,
        mean: Tensor,
        carried_elites: Tensor | None = None,
        carried: Tensor | None = None,
    ) -> PlanResult:
        """Runs the optimiser from ``mean [B, T, a]``: the plan to act on, the final mean and (iCEM) the
        last elites. CEM acts on its final mean and keeps no elites; ``carried_elites`` and ``carried``
        are iCEM's memory of the previous call (:func:`~torchrl_domino.planners.optimizer.icem_optimize`)."""
        objective = self.objective(obs, context, heads)
        sizes = {"population": self.population, "num_elites": self.num_elites, "iterations": self.iterations}
        bounds = (self.init_var, self.action_low, self.action_high)
        if self.optimizer == "icem":
            return icem_optimize(
                objective, mean, *bounds, **sizes, momentum=self.momentum, noise_beta=self.noise_beta,
                keep_elite_frac=self.keep_elite_frac, population_decay=self.population_decay,
                keep_best=self.keep_best, carried_elites=carried_elites, carried=carried,
                generator=self.generator,
            )  # fmt: skip
        mean = cem_optimize(
            objective, mean, *bounds, **sizes, momentum=self.momentum, sample_noise=self._sample_noise
        )
        return PlanResult(mean, mean, None)

    def evaluations_per_call(self) -> int:
        """Model evaluations (one row through the model for one step) per env per planning call."""
        if self.optimizer == "icem":
            return icem_evaluations(
                self.population, self.num_elites, self.iterations, self.population_decay,
                self.keep_elite_frac, self.horizon, self.num_particles,
            )  # fmt: skip
        return self.population * self.iterations * self.horizon * self.num_particles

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
        new_episode = ~mask.any(-1)
        mean = self._initial_mean(obs.shape[0], new_episode=new_episode)
        result = self.plan(obs, context, heads, mean, self._carried_elites(obs.shape[0]), ~new_episode)
        self._store_plan(result.mean, result.elites)
        action = result.solution[:, 0].to(obs.dtype)
        tensordict.set(self.action_key, action.reshape(*batch_shape, action.shape[-1]))
        return tensordict
