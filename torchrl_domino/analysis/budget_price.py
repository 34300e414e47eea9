"""What a model-based budget costs: planner calls, model rows, FLOPs and gradient steps, from its config.

``benchmarks/budget_price.py`` multiplies these counts by per-call times it measures, for
docs/performance.md ("The price of budget=official"). Everything here is arithmetic on a composed
config (``torchrl_domino.training.config.checks.compose_config``) and the dynamics' layer shapes; it runs
no model.

A **planner call** is one MPC step of ``B`` envs planned together: ``iterations`` CEM rounds of
``population`` candidates (iCEM: its decaying population with the carried elites,
:func:`~torchrl_domino.planners.optimizer.icem_evaluations`), each rolled out ``horizon`` steps as
``particles`` trajectories. Its **model rows** are the dynamics evaluations it asks for. Each particle
runs through its own ensemble member only (:class:`~torchrl_domino.planners.folded_dynamics.FoldedEnsemble`),
so a row costs ``2 · Σ in · out`` FLOPs over the dynamics' linear layers. **Every-member rows** are what
the generic path computes instead (``ContextualDynamics.predict_delta`` runs every member on every row,
then one member's output is kept): the planner's cost before issue 47, ``rows · ensemble_size``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from omegaconf import DictConfig

from torchrl_domino.planners.optimizer import icem_evaluations


@dataclass(frozen=True)
class PhaseCalls:
    """Planner calls of one phase at one batch size ``B`` (envs planned in one call)."""

    phase: str  # "collect", "evaluate (interim)", "evaluate (final)"
    calls: int
    batch: int


@dataclass(frozen=True)
class BudgetCounts:
    """The counts of one model-based run of a budget on one env."""

    episode_len: int
    env_steps: int  # collected
    phases: tuple[PhaseCalls, ...]
    rows_per_env_call: int  # candidates over the iterations · particles · horizon
    ensemble_size: int
    member_row_flops: int  # 2 · Σ in · out
    gradient_steps: int
    batch_size: int

    @property
    def planned_env_steps(self) -> int:
        """Env steps acted by the planner: collection after iteration 0, and every evaluation."""
        return sum(phase.calls * phase.batch for phase in self.phases)

    @property
    def model_rows(self) -> int:
        return self.planned_env_steps * self.rows_per_env_call

    @property
    def every_member_rows(self) -> int:
        """Rows of the generic path, every member on every row (before issue 47)."""
        return self.model_rows * self.ensemble_size

    @property
    def planning_flops(self) -> float:
        """FLOPs of the planner's path: each particle through its own member only."""
        return float(self.model_rows) * self.member_row_flops

    @property
    def planning_flops_every_member(self) -> float:
        """FLOPs of the generic path, every member on every row (the planner's before issue 47)."""
        return float(self.every_member_rows) * self.member_row_flops

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["phases"] = [asdict(phase) for phase in self.phases]
        for name in ("planned_env_steps", "model_rows", "every_member_rows", "planning_flops",
                     "planning_flops_every_member"):  # fmt: skip
            out[name] = getattr(self, name)
        return out


def linear_flops(shapes: list[tuple[int, int]]) -> int:
    """``2 · Σ in · out``: the multiply-adds of one row through linear layers of ``(in, out)`` shapes."""
    return 2 * sum(fan_in * fan_out for fan_in, fan_out in shapes)


def gradient_steps(iterations: int, frames_per_iteration: int, epochs: int, batch_size: int) -> int:
    """Algorithm 1's gradient steps in a run: after iteration ``i``, ``epochs · ⌈len(buffer) / batch⌉``
    with every collected step in the buffer (``ModelBasedTrainer._train_epochs``)."""
    return sum(epochs * math.ceil(frames_per_iteration * (i + 1) / batch_size) for i in range(iterations))


def rows_per_env_call(planner: DictConfig, particles: int) -> int:
    """Model rows one env's planning call asks for, under ``planner.optimizer`` (CEM if unset)."""
    if planner.get("optimizer", "cem") == "icem":
        return icem_evaluations(
            planner.population, planner.num_elites, planner.iterations, planner.population_decay,
            planner.keep_elite_frac, planner.horizon, particles,
        )  # fmt: skip
    return planner.population * particles * planner.horizon * planner.iterations


def budget_counts(
    cfg: DictConfig, num_train_settings: int, num_test_settings: int, layer_shapes: list[tuple[int, int]]
) -> BudgetCounts:
    """The counts of ``cfg``'s run (``algo=mb``): ``num_*_settings`` are the env's split sizes (what a
    ``null`` setting count means), ``layer_shapes`` the dynamics' ``(in, out)`` per linear layer."""
    algo, planner, env = cfg.algo, cfg.planner, cfg.env
    episode_len = env.episode_len
    eval_len = algo.get("eval_episode_len") or episode_len
    ensemble_size = cfg.dynamics.get("ensemble_size", 1)
    particles = planner.num_particles or (20 if ensemble_size > 1 else 1)  # ContextCEMPlanner's rule

    def count(value: int | None, available: int) -> int:
        return available if value is None else min(value, available)

    def settings(train: int | None, test: int | None) -> int:
        return count(train, num_train_settings) + count(test, num_test_settings)

    def interim_or_final(interim: int | None, final: int | None) -> int | None:
        return final if interim is None else interim  # null: as many as the last (evaluation_plan)

    final = settings(algo.eval_train_settings, algo.eval_test_settings)
    interim = settings(
        interim_or_final(algo.interim_eval_train_settings, algo.eval_train_settings),
        interim_or_final(algo.interim_eval_test_settings, algo.eval_test_settings),
    )
    iterations = algo.iterations
    phases = (
        PhaseCalls("collect", (iterations - 1) * episode_len, algo.trajectories_per_iteration),
        PhaseCalls("evaluate (interim)", (iterations - 1) * eval_len, interim),
        PhaseCalls("evaluate (final)", eval_len, final),
    )
    frames_per_iteration = algo.trajectories_per_iteration * episode_len
    return BudgetCounts(
        episode_len=episode_len,
        env_steps=iterations * frames_per_iteration,
        phases=phases,
        rows_per_env_call=rows_per_env_call(planner, particles),
        ensemble_size=ensemble_size,
        member_row_flops=linear_flops(layer_shapes),
        gradient_steps=gradient_steps(iterations, frames_per_iteration, algo.epochs, algo.batch_size),
        batch_size=algo.batch_size,
    )
