"""Does a trained model rank the planner's candidate plans as the real env does?

A planner earns what its model's ranking of action sequences is worth: CEM keeps the plans the model
scores highest, so a model that predicts one step well can still plan badly if its errors, compounded
over the 30-step horizon, reorder the candidates (or favour plans that exploit them). This module
measures that ranking directly, at states the run's own planner visits:

1. at a state ``s_t`` of a collected episode, with the history the planner saw there, draw candidate
   plans ``[K, T, a]``: the planner's own CEM plan from ``s_t``, the actions the episode really took next,
   that CEM plan under Gaussian noise of several scales, and uniform random plans;
2. score each with the model exactly as the planner does (``ContextCEMPlanner.objective``: the same
   context, head choice, particles and compute dtype), for every horizon prefix ``h <= T``;
3. execute each open-loop in the real simulator restored to ``s_t`` (the setting's physics), and sum the
   real rewards of the same prefixes;
4. per state: the Spearman rank correlation of predicted and real returns over the candidates, the
   regret of the model's choice (best real return minus the real return of the model's best), and the
   CEM plan's optimism (its predicted minus its real return).

Restoring ``s_t`` from the observation needs an env whose observation is its simulator state less the
root's x (and y) position, which no reward here reads: HalfCheetah, Ant and the other unclipped
locomotion envs (Hopper clips its observed velocities, so its restore is inexact).
:attr:`StateRanking.restore_error` measures the restore on the episode's own next step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from scipy.stats import spearmanr
from tensordict import TensorDictBase
from torch import Tensor
from tqdm.auto import tqdm

from torchrl_domino import keys
from torchrl_domino.analysis.collecting import Episodes
from torchrl_domino.analysis.loading import AnalysisError, LoadedRun
from torchrl_domino.analysis.simulator import open_loop_returns
from torchrl_domino.modules import encode_context
from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.utils.checks import check_positive_ints


@dataclass(frozen=True)
class StateRanking:
    """The candidates of one state: ``predicted`` and ``real`` ``[len(horizons), K]`` returns, and which
    candidate is which (``kinds`` ``[K]``: ``cem``, ``executed``, ``noise<σ>``, ``random``)."""

    split: str
    setting: dict[str, float]
    step: int
    horizons: tuple[int, ...]
    kinds: tuple[str, ...]
    predicted: np.ndarray
    real: np.ndarray
    restore_error: float


class SimulatorRestore:
    """A MuJoCo env of the run's id in one setting, restored to an observed state on demand.

    The observation must be ``qpos[excluded:]`` then ``qvel`` (``excluded``: the root positions it
    drops); the dropped positions are set to 0, which the locomotion rewards never read.
    """

    def __init__(self, env_id: str, setting: dict[str, float], gym_kwargs: dict | None = None) -> None:
        # gym_kwargs: the run's own (env.mass_scales), so the simulator has the physics the run had
        self.env = gym.make(env_id, **(gym_kwargs or {})).unwrapped
        excluded = getattr(self.env, "excluded_positions", None)
        model = getattr(self.env, "model", None)
        obs_dim = self.env.observation_space.shape[0]
        if excluded is None or model is None or obs_dim != model.nq - excluded + model.nv:
            self.env.close()
            raise AnalysisError(
                f"{env_id}: plan ranking restores the simulator from an observation, which needs a MuJoCo "
                "env observing qpos (less the root's x/y) and qvel, unclipped (HalfCheetah, Ant)"
            )
        self.excluded, self.nq = int(excluded), int(model.nq)
        self.env.reset(seed=0, options={"confounders": dict(setting)})

    def restore(self, obs: np.ndarray) -> None:
        observed = self.nq - self.excluded
        qpos = np.concatenate([np.zeros(self.excluded), obs[:observed]])
        self.env.set_state(qpos.astype(np.float64), obs[observed:].astype(np.float64))

    def returns(self, obs: np.ndarray, plans: np.ndarray, horizons: Sequence[int]) -> np.ndarray:
        """Real returns of open-loop ``plans [K, T, a]`` from ``obs``, summed to each horizon: ``[len, K]``.
        Reward stops at a termination, as the planner's ``done_fn`` stops it."""
        cumulative = open_loop_returns(self.env, lambda: self.restore(obs), plans)
        return cumulative[:, [h - 1 for h in horizons]].T

    def next_obs(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        self.restore(obs)
        return self.env.step(action)[0]

    def close(self) -> None:
        self.env.close()


@dataclass(frozen=True)
class PlanCandidates:
    """What is ranked at each state besides the CEM plan and the executed actions: ``per_noise`` noisy
    copies of the CEM plan at each of ``noise_stds`` (in units of half the action range, clipped to the
    bounds) and ``num_random`` uniform plans."""

    noise_stds: tuple[float, ...] = (0.1, 0.3, 1.0)
    per_noise: int = 8
    num_random: int = 8

    def draw(
        self, cem_plan: Tensor, executed: Tensor, low: Tensor, high: Tensor, generator: torch.Generator
    ) -> tuple[Tensor, tuple[str, ...]]:
        """``[K, T, a]`` candidates (the CEM plan first) and their kinds."""
        plans, kinds = [cem_plan, executed], ["cem", "executed"]
        half_range = (high - low) / 2
        for std in self.noise_stds:
            noise = torch.randn((self.per_noise, *cem_plan.shape), generator=generator) * std * half_range
            plans.extend(torch.maximum(torch.minimum(cem_plan + noise, high), low).unbind(0))
            kinds.extend([f"noise{std:g}"] * self.per_noise)
        uniform = torch.rand((self.num_random, *cem_plan.shape), generator=generator)
        plans.extend((low + uniform * (high - low)).unbind(0))
        kinds.extend(["random"] * self.num_random)
        return torch.stack(plans), tuple(kinds)


@torch.no_grad()
def rank_plans(
    run: LoadedRun,
    episodes: Episodes,
    states_per_episode: int = 4,
    horizons: Sequence[int] = (5, 10, 30),
    candidates: PlanCandidates = PlanCandidates(),
    seed: int = 0,
    progress: bool = True,
) -> list[StateRanking]:
    """:class:`StateRanking` of ``states_per_episode`` states of every episode of ``episodes`` (collected
    with the run's planner), evenly spaced from the first full history to a planning horizon before the
    episode's end.

    The CEM plan is searched afresh at each state (from the middle of the bounds, as at an episode's
    start), with the run's planner, context, head choice and compute dtype; in the episode itself the
    planner started from its warm start, so the executed actions are a second, closed-loop plan.
    """
    planner = getattr(run.trainer, "planner", None)
    if planner is None or run.dynamics is None:
        raise AnalysisError(f"{run.run_dir} is a {run.kind} run; plan ranking needs a model and a planner")
    if not horizons or max(horizons) > planner.horizon or min(horizons) < 1:
        raise AnalysisError(
            f"horizons={list(horizons)} must lie in 1..{planner.horizon}, the planner's horizon"
        )
    check_positive_ints(error=AnalysisError, states_per_episode=states_per_episode)
    generator = torch.Generator().manual_seed(seed)
    run.trainer.planner_generator.manual_seed(seed + 1)
    rollout, valid = episodes.rollout, episodes.valid
    history_len = rollout.get(keys.HISTORY_MASK).shape[-1]
    jobs = []
    for b in range(rollout.shape[0]):
        length = int(valid[b].sum())
        if length - planner.horizon < history_len:
            raise AnalysisError(
                f"an episode of {length} steps has no state with a full history ({history_len} steps) "
                f"and a full horizon ({planner.horizon} steps) after it"
            )
        steps = np.linspace(history_len, length - planner.horizon, states_per_episode).round()
        jobs.extend((b, int(t)) for t in steps)
    rows, restores = [], {}
    try:
        for b, t in tqdm(jobs, desc="ranking plans", disable=not progress):
            if b not in restores:
                restores[b] = SimulatorRestore(
                    run.info.env_id, episodes.settings[b], run.env_factory.gym_kwargs()
                )
            predicted, real, kinds, error = _rank_state(
                run, planner, restores[b], rollout[b], t, horizons, candidates, generator
            )
            rows.append(
                StateRanking(
                    episodes.splits[b],
                    dict(episodes.settings[b]),
                    t,
                    tuple(horizons),
                    kinds,
                    predicted,
                    real,
                    error,
                )
            )
    finally:
        for restore in restores.values():
            restore.close()
    return rows


def _rank_state(
    run: LoadedRun,
    planner: ContextCEMPlanner,
    restore: SimulatorRestore,
    episode: TensorDictBase,
    t: int,
    horizons: Sequence[int],
    candidates: PlanCandidates,
    generator: torch.Generator,
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...], float]:
    """Predicted and real returns ``[len(horizons), K]`` of the candidates at step ``t`` of ``episode``
    (``[T]``), their kinds, and the restore's error on the episode's own next observation."""
    state = episode[t][None]  # a batch of one, as the planner takes it
    obs = state.get(keys.OBSERVATION).float()
    history, mask = state.get(keys.HISTORY), state.get(keys.HISTORY_MASK)
    context = None if run.context_encoder is None else encode_context(run.context_encoder, state)
    heads = planner.select_heads(history, mask, context) if planner.adaptive else None
    middle = ((planner.action_low + planner.action_high) / 2).expand(1, planner.horizon, -1)
    cem_plan = planner.plan(obs, context, heads, middle.clone()).solution[0]
    executed = episode[t : t + planner.horizon].get(keys.ACTION).float()
    plans, kinds = candidates.draw(cem_plan, executed, planner.action_low, planner.action_high, generator)
    objective = planner.objective(obs, context, heads)  # the planner's own scoring
    predicted = np.stack([objective(plans[None, :, :h])[0].numpy() for h in horizons])
    start = obs[0].double().numpy()
    real = restore.returns(start, plans.double().numpy(), horizons)
    recorded_next = episode[t].get(("next", keys.OBSERVATION)).double().numpy()
    error = float(np.abs(restore.next_obs(start, executed[0].double().numpy()) - recorded_next).max())
    return predicted, real, kinds, error


@dataclass(frozen=True)
class RankingSummary:
    """Means over a split's states at one horizon: rank correlation, regret, the CEM plan's optimism and
    real return, the best candidate's real return, and the largest restore error."""

    split: str
    horizon: int
    states: int
    spearman: float
    regret: float
    cem_optimism: float
    cem_real: float
    best_real: float
    restore_error: float


def summarize(rows: Sequence[StateRanking]) -> list[RankingSummary]:
    """One :class:`RankingSummary` per (split, horizon), in the rows' order."""
    summaries = []
    for split in dict.fromkeys(r.split for r in rows):
        chosen = [r for r in rows if r.split == split]
        for i, h in enumerate(chosen[0].horizons):
            correlations = [spearmanr(r.predicted[i], r.real[i]).statistic for r in chosen]
            regrets = [r.real[i].max() - r.real[i][r.predicted[i].argmax()] for r in chosen]
            optimism = [r.predicted[i][0] - r.real[i][0] for r in chosen]  # candidate 0 is the CEM plan
            summaries.append(
                RankingSummary(
                    split=split,
                    horizon=h,
                    states=len(chosen),
                    spearman=float(np.nanmean(correlations)),
                    regret=float(np.mean(regrets)),
                    cem_optimism=float(np.mean(optimism)),
                    cem_real=float(np.mean([r.real[i][0] for r in chosen])),
                    best_real=float(np.mean([r.real[i].max() for r in chosen])),
                    restore_error=float(max(r.restore_error for r in chosen)),
                )
            )
    return summaries


@dataclass(frozen=True)
class PlanOverestimate:
    """How much the model overrates the plan its planner really carried out (the ``executed``
    candidate), over a split's states at one horizon: its mean predicted and real return, their
    difference and that difference's standard error over the states."""

    split: str
    horizon: int
    states: int
    predicted: float
    real: float
    overestimate: float
    standard_error: float


def executed_overestimate(rows: Sequence[StateRanking], horizon: int) -> list[PlanOverestimate]:
    """One :class:`PlanOverestimate` per split of ``rows`` at ``horizon`` (one of the rows' horizons).

    The executed plan is the one a warm-started CEM settled on over many calls, so the longest search of
    any candidate: a model that the search exploits overrates it most."""
    overestimates = []
    for split in dict.fromkeys(r.split for r in rows):
        chosen = [r for r in rows if r.split == split]
        if horizon not in chosen[0].horizons:
            raise AnalysisError(f"horizon {horizon} was not ranked; the rows have {chosen[0].horizons}")
        prefix, column = chosen[0].horizons.index(horizon), chosen[0].kinds.index("executed")
        predicted = np.array([r.predicted[prefix][column] for r in chosen])
        real = np.array([r.real[prefix][column] for r in chosen])
        gap = predicted - real
        overestimates.append(
            PlanOverestimate(
                split=split,
                horizon=horizon,
                states=len(chosen),
                predicted=float(predicted.mean()),
                real=float(real.mean()),
                overestimate=float(gap.mean()),
                standard_error=float(gap.std(ddof=1) / np.sqrt(len(gap))) if len(gap) > 1 else float("nan"),
            )
        )
    return overestimates


def rankings_from_record(states: Sequence[dict]) -> list[StateRanking]:
    """The :class:`StateRanking` rows of one run as ``benchmarks/plan_ranking.py --out`` saved them."""
    return [
        StateRanking(
            **{
                **state,
                "horizons": tuple(state["horizons"]),
                "kinds": tuple(state["kinds"]),
                "predicted": np.asarray(state["predicted"]),
                "real": np.asarray(state["real"]),
            }
        )
        for state in states
    ]
