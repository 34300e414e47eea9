"""What a planner earns per model evaluation, on a fixed trained model (issue 47).

Every planner variant acts through the same loaded run (its dynamics, context encoder, head choice,
reward and termination), in the same settings from the same initial states (one batched rollout per
evaluation seed, :func:`~torchrl_domino.analysis.collecting.collect_episodes`). A variant is our
``ContextCEMPlanner`` with other optimiser settings (CEM at smaller populations, iCEM at several
budgets), or an external single-env optimiser behind the same policy (mbrl-lib's ``ICEMOptimizer`` and
``MPPIOptimizer``, an optional benchmark extra): :class:`ExternalOptimizerPlanner`.

Per variant: the return of every episode, the model evaluations per action (one row through the model
for one step, :meth:`ContextCEMPlanner.evaluations_per_call`) and the planner's milliseconds per action.
:func:`evals_ratio_at_equal_return` divides the reference's evaluations by those of the cheapest variant
whose mean return is within one standard error of the reference's.
"""

from __future__ import annotations

import contextlib
import inspect
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf
from torch import Tensor

from torchrl_domino import keys
from torchrl_domino.analysis.collecting import collect_episodes
from torchrl_domino.analysis.loading import AnalysisError, LoadedRun
from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.planners.optimizer import PlanResult
from torchrl_domino.training.model_based.steps import build_planner


@dataclass(frozen=True)
class PlannerVariant:
    """A planner to compare: ``planner`` keys over the run's own planner config, or ``external``: the
    name of an external optimiser (``"mbrl-icem"``, ``"mbrl-mppi"``) with its keyword arguments."""

    name: str
    planner: Mapping[str, Any] = field(default_factory=dict)
    external: str | None = None
    external_kwargs: Mapping[str, Any] = field(default_factory=dict)


def cem(population: int, iterations: int = 5, elite_share: float = 0.25) -> PlannerVariant:
    elites = max(2, round(population * elite_share))
    return PlannerVariant(
        f"cem-{population}x{iterations}",
        {"optimizer": "cem", "population": population, "num_elites": elites, "iterations": iterations},
    )


def icem(population: int, iterations: int, elite_share: float = 0.1, **knobs: Any) -> PlannerVariant:
    """iCEM at ``population × iterations`` (10 % elites); ``knobs`` (``keep_best``, ``noise_beta``, ...)
    name themselves in the variant's name: ``icem-100x3-keep_best=False``."""
    elites = max(2, math.ceil(population * elite_share))  # iCEM and mbrl-lib: 10 % elites
    suffix = "".join(f"-{key}={value}" for key, value in knobs.items())
    return PlannerVariant(
        f"icem-{population}x{iterations}{suffix}",
        {"optimizer": "icem", "population": population, "num_elites": elites, "iterations": iterations,
         **knobs},
    )  # fmt: skip


REFERENCE = cem(200)  # the paper's CEM: 200 candidates, 50 elites, 5 iterations
VARIANTS: tuple[PlannerVariant, ...] = (
    REFERENCE,
    cem(100),
    cem(50),
    cem(100, iterations=3),
    icem(200, 5),
    icem(100, 3),
    icem(50, 4),
    icem(50, 3),
    icem(25, 4),
    icem(100, 3, keep_best=False),  # act on the final mean, as CEM does
    icem(100, 3, noise_beta=0.0),  # white noise
    icem(50, 4, noise_beta=0.0),
    icem(50, 3, noise_beta=0.0),
    icem(25, 4, noise_beta=0.0),
    icem(100, 3, noise_beta=0.0, keep_best=False),
    icem(200, 5, keep_best=False),
    PlannerVariant(
        "mbrl-icem-100x3", icem(100, 3).planner, "mbrl-icem",
        {"population_decay_factor": 1.25, "colored_noise_exponent": 2.0, "keep_elite_frac": 0.3},
    ),
    PlannerVariant(
        "mbrl-mppi-200x5", {"population": 200, "iterations": 5}, "mbrl-mppi",
        {"gamma": 0.9, "sigma": 1.0, "beta": 0.9},  # mbrl-lib's pets_mppi_halfcheetah values
    ),
)  # fmt: skip


EXTERNAL = ("mbrl-icem", "mbrl-mppi")


def particles(count: int, noise: bool = True) -> PlannerVariant:
    """CEM 200 × 5 over an ensemble with ``count`` particles (``noise``: sampled, else each particle on
    its member's mean; one particle: the members' mean)."""
    name = f"cem-200x5-p{count}" + ("" if noise or count == 1 else "-means")
    return PlannerVariant(name, {**REFERENCE.planner, "num_particles": count, "particle_noise": noise})


def particle_variants(ensemble_size: int) -> tuple[PlannerVariant, ...]:
    """The particle counts to compare on a trained ensemble of ``ensemble_size`` members: 1 (the members'
    mean), E deterministic (one per member, on its mean), E sampled, and 20 sampled (PETS, T-MCL and the
    official code). The first sampled count at or above 20 is the reference."""
    return (
        particles(1),
        particles(ensemble_size, noise=False),
        particles(ensemble_size),
        particles(20),
    )


class ExternalOptimizerPlanner(ContextCEMPlanner):
    """``ContextCEMPlanner`` with a single-env optimiser of mbrl-lib's interface in place of CEM.

    ``make_optimizer(low [T, a], high [T, a])`` builds one optimiser per env (``optimize(obj_fun, x0)
    -> [T, a]``, where ``obj_fun`` maps ``[n, T, a]`` to ``[n]``); an env that starts an episode gets a
    new one, since such optimisers keep their own memory between calls. Everything else (context, head
    choice, particles, warm start, done-awareness) is the base planner's. The optimisers' solution is
    also the next call's warm start, as mbrl-lib's ``TrajectoryOptimizer`` keeps it.
    """

    def __init__(self, *args: Any, make_optimizer: Callable[[Tensor, Tensor], Any], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.make_optimizer = make_optimizer
        self._optimizers: list[Any] = []
        self._scored, self._env_calls = 0, 0  # candidates scored, (env, call) pairs: the real count

    def reset_plans(self) -> None:
        super().reset_plans()
        self._optimizers = []

    def _optimizer(self, env: int, fresh: bool) -> Any:
        if fresh or env >= len(self._optimizers):
            bounds = (self.action_low.expand(self.horizon, -1), self.action_high.expand(self.horizon, -1))
            optimizer = self.make_optimizer(*bounds)
            if env >= len(self._optimizers):
                self._optimizers.append(optimizer)
            self._optimizers[env] = optimizer
        return self._optimizers[env]

    def plan(
        self,
        obs: Tensor,
        context: Tensor | None,
        heads: Tensor | None,
        mean: Tensor,
        carried_elites: Tensor | None = None,
        carried: Tensor | None = None,
    ) -> PlanResult:
        solutions = []
        for env in range(obs.shape[0]):
            one = slice(env, env + 1)
            env_context = None if context is None else context[one]
            env_heads = None if heads is None else heads[one]
            objective = self.objective(obs[one], env_context, env_heads)
            fresh = carried is None or not bool(carried[env])
            optimizer = self._optimizer(env, fresh)
            solution = optimizer.optimize(partial(self._score, objective), x0=mean[env])
            solutions.append(solution.to(mean))
            self._env_calls += 1
        solution = torch.stack(solutions)
        return PlanResult(solution, solution, None)

    def _score(self, objective: Callable[[Tensor], Tensor], candidates: Tensor) -> Tensor:
        """One env's ``[n, T, a] -> [n]``, counted."""
        self._scored += candidates.shape[0]
        return objective(candidates[None])[0]

    def evaluations_per_call(self) -> int:
        """Counted over the calls so far (the optimisers decide their populations); nominal before."""
        if not self._env_calls:
            return self.population * self.iterations * self.horizon * self.num_particles
        return round(self._scored / self._env_calls) * self.horizon * self.num_particles


def mbrl_optimizer_factory(variant: PlannerVariant, sizes: Mapping[str, Any]) -> Callable[..., Any]:
    """``make_optimizer(low, high)`` for an mbrl-lib optimiser; an :class:`AnalysisError` naming the
    install when mbrl-lib is missing (``pip install --no-deps mbrl==0.2.0 termcolor``: its own pins,
    hydra-core 1.0.3 and gymnasium 0.26.3, would replace the project's)."""
    try:
        from mbrl.planning import ICEMOptimizer, MPPIOptimizer
    except ImportError as error:
        raise AnalysisError(
            f"{variant.name} needs mbrl-lib ({error}); install it without its pinned dependencies: "
            "pip install --no-deps mbrl==0.2.0 termcolor"
        ) from None
    kwargs = dict(variant.external_kwargs)

    def make(low: Tensor, high: Tensor) -> Any:
        bounds = {"lower_bound": low.tolist(), "upper_bound": high.tolist(), "device": low.device}
        if variant.external == "mbrl-icem":
            return ICEMOptimizer(
                num_iterations=sizes["iterations"], elite_ratio=sizes["num_elites"] / sizes["population"],
                population_size=sizes["population"], alpha=sizes.get("momentum", 0.1),
                return_mean_elites=False, **kwargs, **bounds,
            )  # fmt: skip
        return MPPIOptimizer(
            num_iterations=sizes["iterations"], population_size=sizes["population"], **kwargs, **bounds
        )

    return make


def variant_planner(run: LoadedRun, variant: PlannerVariant) -> ContextCEMPlanner:
    """The variant's planner over ``run``'s model, built as the run builds its own (the recipe's
    planner config, then the variant's keys), seeded by the run's planner generator."""
    saved = OmegaConf.to_container(run.cfg.planner, resolve=True)
    values = {key: value for key, value in saved.items() if not key.startswith("_")}
    settable = set(values) | set(inspect.signature(ContextCEMPlanner).parameters)
    unknown = [key for key in variant.planner if key not in settable]
    if unknown:
        raise AnalysisError(f"{variant.name}: {unknown} are not ContextCEMPlanner arguments")
    sizes = {**values, **variant.planner}
    if variant.external is None:
        factory = partial(instantiate(run.cfg.planner), **variant.planner)
    elif variant.external in EXTERNAL:
        make = mbrl_optimizer_factory(variant, sizes)
        factory = partial(ExternalOptimizerPlanner, **sizes, make_optimizer=make)
    else:
        raise AnalysisError(f"{variant.name}: external={variant.external!r} is not one of {EXTERNAL}")
    return build_planner(factory, run.trainer.model, run.info, run.trainer.planner_generator)


@contextlib.contextmanager
def acting_with(run: LoadedRun, planner: ContextCEMPlanner) -> Iterator[None]:
    """The run acts with ``planner`` inside the block (its own planner is put back after)."""
    own = run.trainer.planner
    run.trainer.planner = planner
    try:
        yield
    finally:
        run.trainer.planner = own


@dataclass(frozen=True)
class QualityRow:
    """One variant's episodes: ``returns`` per episode (settings × seeds), evaluations per action, and
    the planner's ms per action (its time over the actions of every env)."""

    variant: str
    returns: tuple[float, ...]
    splits: tuple[str, ...]
    evaluations_per_action: int
    ms_per_action: float

    @property
    def mean(self) -> float:
        return sum(self.returns) / len(self.returns)

    @property
    def sem(self) -> float:
        n = len(self.returns)
        if n < 2:
            return math.nan
        variance = sum((r - self.mean) ** 2 for r in self.returns) / (n - 1)
        return math.sqrt(variance / n)

    def split_mean(self, split: str) -> float:
        chosen = [r for r, s in zip(self.returns, self.splits, strict=True) if s == split]
        return sum(chosen) / len(chosen) if chosen else math.nan


def play_variant(
    run: LoadedRun,
    variant: PlannerVariant,
    settings: Mapping[str, Sequence[Mapping[str, float]]],
    seeds: Sequence[int],
    progress: bool = False,
) -> QualityRow:
    """``variant`` in every setting of ``settings`` for each evaluation seed: one batched rollout per seed
    from the seed's initial states (the same for every variant)."""
    planner = variant_planner(run, variant)
    seconds, actions = [0.0], [0]

    def start(module, args):  # a forward pre-hook's signature
        seconds.append(-time.perf_counter())

    def stop(module, args, out):
        seconds[-1] += time.perf_counter()
        actions[0] += int(out.get(keys.ACTION).shape[:-1].numel())

    handles = [planner.register_forward_pre_hook(start), planner.register_forward_hook(stop)]
    returns: list[float] = []
    splits: list[str] = []
    try:
        with acting_with(run, planner):
            for seed in seeds:
                episodes = collect_episodes(run, settings, 1, seed=seed, progress=progress)
                reward = episodes.rollout.get(("next", "reward")).squeeze(-1)
                returns += (reward * episodes.valid).sum(-1).tolist()
                splits += episodes.splits
    finally:
        for handle in handles:
            handle.remove()
    return QualityRow(
        variant.name, tuple(returns), tuple(splits), planner.evaluations_per_call(),
        1e3 * sum(seconds) / max(actions[0], 1),
    )  # fmt: skip


def evals_ratio_at_equal_return(
    rows: Sequence[QualityRow], reference: str = REFERENCE.name
) -> tuple[float, str]:
    """The reference's evaluations per action over those of the cheapest row whose mean return is within
    one standard error (the reference's) of the reference's mean or above it, and that row's name."""
    by_name = {row.variant: row for row in rows}
    if reference not in by_name:
        raise AnalysisError(f"the reference variant {reference} was not played")
    ref = by_name[reference]
    holding = [row for row in rows if row.mean >= ref.mean - ref.sem]
    cheapest = min(holding, key=lambda row: row.evaluations_per_action)
    return ref.evaluations_per_action / cheapest.evaluations_per_action, cheapest.variant
