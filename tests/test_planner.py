"""ContextCEMPlanner: reaches a goal on a known model, beats random actions, bounds, warm start, heads,
batching, and running as a Collector policy on a domino env."""

from __future__ import annotations

import pytest
import torch
from point_mass import DIM, DT, GOAL, H, PointMass, distance_reward, make_planner, run_episode, state_td
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import Compose, DoubleToFloat, GymEnv, TransformedEnv

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.modules import ContextualDynamics
from torchrl_domino.planners import ContextCEMPlanner, cem_optimize, model_step, pick_heads, predicted_returns
from torchrl_domino.transforms import ConfounderSampler, HistoryStack


def random_policy(td):
    return td.set("action", torch.rand(td.batch_size[0], DIM) * 2 - 1)


def test_reaches_the_goal_and_beats_random_actions():
    torch.manual_seed(0)
    final, planned_return = run_episode(make_planner())
    assert (final[0] - GOAL).norm() < 0.1
    _, random_return = run_episode(random_policy)
    assert planned_return > random_return + 10.0


def test_actions_stay_inside_the_bounds():
    planner = ContextCEMPlanner(
        PointMass(),
        lambda o, a, n: n.sum(-1) * 100,
        torch.tensor([-0.3, 0.0]),
        torch.tensor([0.2, 0.5]),
        horizon=5,
        population=50,
        num_elites=10,
        iterations=3,
    )
    action = planner(state_td(torch.zeros(7, DIM)))["action"]
    assert (action >= torch.tensor([-0.3, 0.0])).all() and (action <= torch.tensor([0.2, 0.5])).all()


def test_warm_start_shift_and_reset_only_for_new_episodes():
    planner = make_planner()
    obs = torch.zeros(2, DIM)
    planner(state_td(obs))
    stored = planner._plan_mean.clone()
    middle = torch.zeros(DIM)
    assert torch.equal(stored[:, -1], middle.expand(2, -1))
    # env 0 continues (history present), env 1 starts a new episode (empty history).
    history = torch.zeros(2, H, 3 * DIM)
    mask = torch.tensor([[False, False, False, True], [False] * H])
    initial = planner._initial_mean(2, new_episode=~mask.any(-1))
    assert torch.equal(initial[0], stored[0])
    assert torch.equal(initial[1], middle.expand(planner.horizon, -1))
    planner(state_td(obs, history, mask))


def test_adaptive_selection_picks_the_lowest_error_head():
    model = PointMass(gains=(0.5, 1.0, 2.0))  # the real system has gain 1
    planner = make_planner(model)
    obs = torch.zeros(3, H, DIM)
    action = torch.rand(3, H, DIM) * 2 - 1
    history = torch.cat([obs, action, DT * action], -1)
    mask = torch.ones(3, H, dtype=torch.bool)
    assert planner.select_heads(history, mask, None).tolist() == [1, 1, 1]
    history[2, :, -DIM:] = DT * 2.0 * action[2]  # env 2 behaves like head 2
    mask[1] = False  # env 1 has no history yet: a random head
    heads = planner.select_heads(history, mask, None)
    assert heads[0] == 1 and heads[2] == 2 and 0 <= heads[1] < 3


def test_batched_call_equals_separate_calls_with_the_same_noise(monkeypatch):
    planner = make_planner()
    generator = torch.Generator().manual_seed(3)
    base = torch.randn(1, planner.population, planner.horizon, DIM, generator=generator)
    monkeypatch.setattr(planner, "_sample_noise", lambda shape, like: base.expand(shape[0], -1, -1, -1))
    obs = torch.tensor([[0.0, 0.0], [2.0, 1.0]])
    batched = planner(state_td(obs))["action"]
    separate = []
    for row in obs:
        planner.reset_plans()
        separate.append(planner(state_td(row[None]))["action"])
    assert torch.allclose(batched, torch.cat(separate), atol=1e-6)


def test_done_fn_stops_reward_after_termination():
    planner = make_planner(done_fn=lambda next_obs: next_obs[..., 0] > 0.05)
    actions = torch.ones(1, 1, planner.horizon, DIM)
    step_fn = model_step(planner.dynamics, None, None, batch=1)
    with_done = predicted_returns(torch.zeros(1, DIM), step_fn, actions, distance_reward, planner.done_fn)
    without = predicted_returns(torch.zeros(1, DIM), step_fn, actions, distance_reward)
    assert with_done > without  # the (negative) rewards after the predicted termination are dropped


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_elites=300"):
        make_planner(num_elites=300, population=200)
    with pytest.raises(ValueError, match="low < high"):
        ContextCEMPlanner(PointMass(), distance_reward, torch.ones(2), torch.zeros(2))


def test_runs_as_a_collector_policy_on_a_domino_env():
    env = TransformedEnv(
        GymEnv("domino_envs/Pendulum-m-l-v0", max_episode_steps=20),
        Compose(ConfounderSampler(split="test"), DoubleToFloat(), HistoryStack(history_len=10)),
    )
    dynamics = ContextualDynamics(3, 1, context_size=0, context_mode="none", num_heads=3)
    planner = ContextCEMPlanner(
        dynamics,
        env.transform[0].reward_fn,  # ConfounderSampler's public accessor
        env.action_spec.space.low,
        env.action_spec.space.high,
        horizon=5,
        population=20,
        num_elites=5,
        iterations=2,
    )
    collector = Collector(
        env, planner, frames_per_batch=25, total_frames=25, auto_register_policy_transforms=False
    )
    batch = next(iter(collector))
    collector.shutdown()
    assert batch["action"].shape == (25, 1)
    assert (batch["action"].abs() <= 2.0).all()
    assert batch["next", "done"].any()  # crossed an episode boundary (20-step episodes)


def test_bfloat16_planning_matches_float32_predicted_return(monkeypatch):
    torch.manual_seed(0)
    dynamics = ContextualDynamics(5, 2, context_size=20, context_mode="input", num_heads=3)
    dynamics.fit_normalizers(torch.randn(500, 5), torch.rand(500, 2) * 2 - 1, torch.randn(500, 5))

    def reward(obs, action, next_obs):
        return -(next_obs**2).sum(-1) - 0.1 * (action**2).sum(-1)

    obs, context = torch.randn(4, 5), torch.randn(4, 2, 10)
    noise = torch.empty(4, 100, 10, 2)
    torch.nn.init.trunc_normal_(noise, a=-2.0, b=2.0, generator=torch.Generator().manual_seed(1))
    plans = {}
    for dtype in (None, torch.bfloat16):
        planner = ContextCEMPlanner(
            dynamics,
            reward,
            -torch.ones(2),
            torch.ones(2),
            horizon=10,
            population=100,
            num_elites=20,
            iterations=4,
            adaptive=False,
            compute_dtype=dtype,
        )
        monkeypatch.setattr(planner, "_sample_noise", lambda shape, like: noise)
        plans[dtype] = planner.plan(obs, context, None, torch.zeros(4, 10, 2)).solution
    # score both plans with the float32 model
    step_fn = model_step(dynamics, context, None, batch=4)
    returns = {k: predicted_returns(obs, step_fn, plan[:, None], reward) for k, plan in plans.items()}
    relative = (returns[torch.bfloat16] - returns[None]).abs() / returns[None].abs()
    assert (relative < 0.05).all()


def test_truncated_normal_noise():
    noise = make_planner()._sample_noise(torch.Size((100_000,)), torch.zeros(1))
    assert noise.abs().max() <= 2.0
    assert abs(float(noise.mean())) < 0.02
    assert abs(float(noise.std()) - 0.8796) < 0.01  # the std of N(0, 1) truncated to [-2, 2]


def test_ensemble_particles_follow_the_members():
    dynamics = ContextualDynamics(3, 1, context_size=0, context_mode="none", num_heads=2, ensemble_size=4)
    planner = make_planner(
        dynamics,
        lambda o, a, n: -(n**2).sum(-1),
        act_dim=1,
        horizon=4,
        population=16,
        num_elites=4,
        iterations=2,
    )
    assert planner.num_particles == 20  # trajectory sampling through the ensemble by default
    delta = torch.arange(4.0).view(1, 1, 1, 4, 1, 1).expand(2, 3, 20, 4, 2, 3)  # member m predicts m
    picked = pick_heads(delta, torch.tensor([0, 1]).view(-1, 1, 1), by_particle=True)
    assert torch.equal(picked[0, 0, :, 0], torch.arange(20.0) % 4)  # particle r follows member r mod E
    td = state_td(torch.zeros(2, 3))
    td["history"] = torch.zeros(2, H, 7)
    action = planner(td)["action"]
    assert action.shape == (2, 1) and (action.abs() <= 1).all()


def test_cem_optimize_is_model_free():
    target = torch.tensor([0.5, -0.25])

    def objective(candidates):  # [B, P, T, a] -> [B, P]
        return -(candidates - target).pow(2).sum((-1, -2))

    mean = cem_optimize(
        objective,
        torch.zeros(2, 3, DIM),
        0.25,
        -torch.ones(DIM),
        torch.ones(DIM),
        population=200,
        num_elites=20,
        iterations=6,
        generator=torch.Generator().manual_seed(0),
    )
    assert (mean - target).abs().max() < 0.05


def test_deprecated_alias_warns():
    from torchrl_domino.planners import CEMPlanner

    with pytest.warns(DeprecationWarning, match="ContextCEMPlanner"):
        planner = CEMPlanner(PointMass(), distance_reward, -torch.ones(DIM), torch.ones(DIM))
    assert isinstance(planner, ContextCEMPlanner)


def test_context_is_declared_when_read_from_the_tensordict():
    dynamics = ContextualDynamics(3, 2, context_size=4, context_mode="input", num_heads=2)
    planner = ContextCEMPlanner(dynamics, distance_reward, -torch.ones(2), torch.ones(2))
    assert "context" in planner.in_keys
    assert "context" not in make_planner().in_keys  # a model without a context


# Actions of the planner before it was split into optimiser, rollout and policy (same model, same seed):
# the split must draw the same random numbers in the same order. They were bit-identical on the CPU that
# recorded them; another CPU's matmul kernels round differently (2e-8 apart on an AVX2 AMD EPYC), so the
# test allows float32 rounding and nothing more: a changed draw or order moves actions by far more.
RECORDED = {
    "folded": [
        [
            [-0.036396343261003494, 0.03930473327636719],
            [0.14925983548164368, 0.01282893493771553],
            [0.47408297657966614, -0.5611993074417114],
        ],
        [
            [-0.20412597060203552, 0.18410269916057587],
            [-0.20411664247512817, 0.044957853853702545],
            [0.7072901129722595, -0.3105504810810089],
        ],
    ],
    "ensemble": [
        [
            [-0.05106785520911217, 0.05636398494243622],
            [-0.5579132437705994, 0.34581509232521057],
            [0.43980804085731506, 0.21912328898906708],
        ],
        [
            [-0.18714280426502228, 0.3304785490036011],
            [-0.2968722879886627, 0.571506142616272],
            [0.20945101976394653, -0.04970569908618927],
        ],
    ],
}


@pytest.mark.parametrize("case", ["folded", "ensemble"])
def test_actions_equal_the_unsplit_planners_to_float_rounding(case):
    torch.manual_seed(0)
    folded = ContextualDynamics(3, 2, context_size=4, context_mode="input", num_heads=3)
    folded.fit_normalizers(torch.randn(200, 3), torch.rand(200, 2) * 2 - 1, torch.randn(200, 3))
    ensemble = ContextualDynamics(3, 2, context_size=4, context_mode="heads", num_heads=2, ensemble_size=3)
    models = {
        "folded": (folded, {}),
        "ensemble": (ensemble, {"num_particles": 4, "done_fn": lambda n: n[..., 0] > 1.0}),
    }
    model, extra = models[case]
    planner = make_planner(
        model,
        lambda o, a, n: -(n**2).sum(-1) - 0.1 * (a**2).sum(-1),
        act_dim=2,
        seed=7,
        **{"horizon": 5, "population": 16, "num_elites": 4, "iterations": 3, **extra},
    )
    g = torch.Generator().manual_seed(1)
    obs, history = torch.randn(3, 3, generator=g), torch.randn(3, 4, 8, generator=g)
    mask = torch.tensor([[True] * 4, [False, False, True, True], [False] * 4])
    context = torch.randn(3, 2, 2, generator=g)
    actions = []
    for _ in range(2):  # the second call starts from the first one's warm start
        td = TensorDict(
            {"observation": obs, "history": history, "history_mask": mask, "context": context}, [3]
        )
        actions.append(planner(td)["action"])
    torch.testing.assert_close(torch.stack(actions), torch.tensor(RECORDED[case]), rtol=0, atol=1e-6)
