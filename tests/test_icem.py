"""planner=icem: colored noise with the asked spectrum, elites carried across iterations and calls, the
decaying population, repeatable plans, and the goal reached on a known model; and the ensemble fast path,
each particle through its own member only, equal to the generic path that runs every member."""

from __future__ import annotations

import math

import pytest
import torch
from point_mass import DIM, GOAL, PointMass, make_planner, run_episode, state_td

from torchrl_domino.modules import ContextualDynamics
from torchrl_domino.planners import colored_noise, icem_optimize, model_step
from torchrl_domino.planners.optimizer import icem_evaluations, icem_population
from torchrl_domino.planners.rollout import FoldedStep, ParticleStep


def spectrum_slope(noise: torch.Tensor) -> float:
    """Least-squares slope of log power against log frequency, ``noise [n, T]`` (DC and Nyquist left out)."""
    power = torch.fft.rfft(noise, dim=-1).abs().pow(2).mean(0)[1:-1]
    freqs = torch.fft.rfftfreq(noise.shape[-1])[1:-1]
    x, y = freqs.log(), power.log()
    return float(((x - x.mean()) * (y - y.mean())).sum() / (x - x.mean()).pow(2).sum())


@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0, 2.5])
def test_colored_noise_has_the_asked_spectrum_slope(beta):
    noise = colored_noise(beta, torch.Size((2000, 64, 2)), torch.Generator().manual_seed(0))
    assert noise.shape == (2000, 64, 2)  # time on the second-last dim, as action sequences [*, T, a]
    assert abs(spectrum_slope(noise[..., 0]) + beta) < 0.1
    assert abs(spectrum_slope(noise[..., 1]) + beta) < 0.1  # each action dim its own series
    assert 0.95 < float(noise.std()) < 1.25


def quadratic(target: torch.Tensor, log: list | None = None):
    def objective(candidates):  # [B, P, T, a] -> [B, P]
        if log is not None:
            log.append(candidates.clone())
        return -(candidates - target[:, None]).pow(2).sum((-1, -2))

    return objective


SIZES = {"population": 40, "num_elites": 10, "iterations": 4, "population_decay": 1.5, "keep_elite_frac": 0.3}


def test_the_population_decays_and_elites_carry_over():
    candidates: list[torch.Tensor] = []
    target = torch.full((2, 5, DIM), 0.3)
    carried = torch.rand(2, 10, 5, DIM) * 2 - 1
    result = icem_optimize(
        quadratic(target, candidates), torch.zeros(2, 5, DIM), 0.25, -torch.ones(DIM), torch.ones(DIM),
        **SIZES, carried_elites=carried, generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    keep = math.ceil(0.3 * 10)
    decayed = [icem_population(40, 10, 1.5, i) for i in range(4)]
    assert decayed == [40, 27, 20, 20]  # max(⌈40 / 1.5^i⌉, 2 · elites)
    assert [c.shape[1] for c in candidates] == [40 + keep, 27 + keep, 20 + keep, 20 + keep + 1]
    assert icem_evaluations(40, 10, 4, 1.5, 0.3, horizon=5) == sum(c.shape[1] for c in candidates) * 5
    # the first iteration's kept candidates are carried elites, their last step drawn anew
    kept = candidates[0][:, 40:]
    assert all(any(torch.equal(k[:-1], c[:-1]) for c in carried[b]) for b in range(2) for k in kept[b])
    # every later iteration carries elites of the one before: the best of iteration i is among them
    for i in range(1, 4):
        before, after = candidates[i - 1], candidates[i]
        scores = quadratic(target)(before)
        elites = before.gather(1, scores.topk(10, dim=1).indices[..., None, None].expand(-1, -1, 5, DIM))
        extra = after[:, decayed[i] : decayed[i] + keep]
        assert all(any(torch.equal(e, x) for x in elites[b]) for b in range(2) for e in extra[b])
    # the mean joins the last iteration; the solution is the best candidate seen
    every = torch.cat(candidates, 1)
    best = every.gather(1, quadratic(target)(every).argmax(1)[:, None, None, None].expand(-1, 1, 5, DIM))
    assert torch.equal(result.solution, best[:, 0])
    assert result.elites.shape == (2, 10, 5, DIM)


def test_an_env_that_starts_an_episode_carries_no_elites():
    candidates: list[torch.Tensor] = []
    carried_elites = torch.full((2, 10, 5, DIM), 0.9)
    icem_optimize(
        quadratic(torch.zeros(2, 5, DIM), candidates), torch.zeros(2, 5, DIM), 1e-6, -torch.ones(DIM),
        torch.ones(DIM), **SIZES, carried_elites=carried_elites, carried=torch.tensor([True, False]),
        generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    kept = candidates[0][:, 40:, :-1]
    assert torch.equal(kept[0], torch.full_like(kept[0], 0.9))
    assert kept[1].abs().max() < 0.05  # drawn around the mean 0 with a tiny variance instead


def test_icem_reaches_the_goal_and_a_call_is_repeatable():
    planner = make_planner(optimizer="icem")
    final, _ = run_episode(planner)
    assert (final[0] - GOAL).norm() < 0.1
    actions = []
    for _ in range(2):
        planner = make_planner(optimizer="icem", seed=3)
        calls = [planner(state_td(torch.zeros(3, DIM)))["action"] for _ in range(2)]  # the 2nd carries
        actions.append(torch.stack(calls))
    assert torch.equal(actions[0], actions[1])
    other = make_planner(optimizer="icem", seed=4)(state_td(torch.zeros(3, DIM)))["action"]
    assert not torch.equal(other, actions[0][0])


def test_icem_carries_shifted_elites_between_calls_and_forgets_them_on_reset():
    planner = make_planner(optimizer="icem")
    planner(state_td(torch.zeros(2, DIM)))
    assert planner._elites.shape == (2, planner.num_elites, planner.horizon, DIM)
    planner.reset_plans()
    assert planner._elites is None and planner._plan_mean is None
    cem = make_planner()  # CEM keeps no elites
    cem(state_td(torch.zeros(2, DIM)))
    assert cem._elites is None


@pytest.mark.parametrize(
    ("knob", "value", "message"),
    [
        ("optimizer", "mppi", "optimizer='mppi' is not allowed; choose one of cem, icem"),
        ("noise_beta", -1.0, "noise_beta=-1.0 must be in [0, 5]"),
        ("keep_elite_frac", 1.5, "keep_elite_frac=1.5 must be in [0, 1]"),
        ("population_decay", 0.5, "population_decay=0.5 must be >= 1"),
    ],
)
def test_a_bad_icem_knob_is_one_line(knob, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        make_planner(PointMass(), **{knob: value})


# ------------------------------------------------------------------------------------ the ensemble path


class Generic:
    """The model behind an interface that is not ``ContextualDynamics``: the generic ``predict_delta``
    path, which computes every member and head on every row."""

    def __init__(self, dynamics: ContextualDynamics) -> None:
        self.dynamics = dynamics
        self.ensemble_size, self.num_heads = dynamics.ensemble_size, dynamics.num_heads

    def predict_delta(self, *args):
        return self.dynamics.predict_delta(*args)


def ensemble(mode: str, members: int) -> ContextualDynamics:
    torch.manual_seed(0)
    dynamics = ContextualDynamics(3, 2, context_size=4 if mode != "none" else 0, context_mode=mode,
                                  num_heads=3, ensemble_size=members)  # fmt: skip
    dynamics.fit_normalizers(torch.randn(200, 3), torch.rand(200, 2) * 2 - 1, torch.randn(200, 3) * 0.3)
    with torch.no_grad():  # members with log-variance bounds of their own
        for param in dynamics.module.member_parameters().values():
            if param.dim() == 2 and param.shape[-1] == 3:
                param.add_(torch.randn_like(param) * 0.5)
    return dynamics


@pytest.mark.parametrize("mode", ["input", "heads", "none"])
@pytest.mark.parametrize(
    ("members", "particles", "noise"),
    [(5, 5, True), (5, 20, True), (3, 4, True), (4, 2, True), (1, 4, True), (5, 5, False), (5, 1, True)],
)
def test_each_particle_through_its_own_member_equals_the_generic_path(mode, members, particles, noise):
    dynamics = ensemble(mode, members)
    batch, population = 2, 7
    context = torch.randn(batch, 2, 2) if mode != "none" else None
    heads = torch.tensor([0, 2])
    state, action = torch.randn(batch, population, particles, 3), torch.rand(batch, population, particles, 2)

    def step(model):
        gen = torch.Generator().manual_seed(3)
        return model_step(model, context, heads, batch, particles, None, gen, particle_noise=noise)

    fast, generic = step(dynamics), step(Generic(dynamics))
    assert isinstance(fast, ParticleStep)
    with torch.no_grad():
        torch.testing.assert_close(fast(state, action), generic(state, action), rtol=1e-5, atol=1e-5)


def test_one_particle_over_an_ensemble_is_the_members_mean():
    dynamics = ensemble("input", 4)
    context, heads = torch.randn(2, 2, 2), torch.tensor([1, 0])
    state, action = torch.randn(2, 6, 1, 3), torch.rand(2, 6, 1, 2)
    with torch.no_grad():
        delta = model_step(dynamics, context, heads, 2, num_particles=1)(state, action)
        mean, _ = dynamics.predict_delta(state, action, context[:, None, None])  # [2, 6, 1, E, K, o]
    chosen = mean.mean(-3).gather(-2, heads.view(2, 1, 1, 1, 1).expand(-1, 6, 1, 1, 3)).squeeze(-2)
    torch.testing.assert_close(delta, chosen, rtol=1e-5, atol=1e-5)


def test_the_single_model_keeps_its_own_fast_path_and_sampled_heads_mean_falls_back():
    single = ensemble("input", 1)
    assert isinstance(model_step(single, torch.randn(2, 2, 2), None, 2), FoldedStep)
    generic = model_step(ensemble("input", 3), torch.randn(2, 2, 2), None, 2, num_particles=3)
    assert not isinstance(generic, FoldedStep | ParticleStep)  # heads' mean of variances: predict_delta
