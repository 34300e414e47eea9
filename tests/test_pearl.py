"""PEARL: the product-of-Gaussians posterior and its KL by hand, gradient routing (critic yes, actor
no), the online test-time posterior, the per-setting replay, and the recipe on every env."""

from __future__ import annotations

import json
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs import TransformedEnv

from torchrl_domino import keys
from torchrl_domino.data.setting_replay import SettingReplay
from torchrl_domino.modules import make_actor
from torchrl_domino.modules.pearl_context import (
    CONTEXT_SET,
    CONTEXT_SET_MASK,
    kl_to_standard_normal,
    make_pearl_inference,
    make_pearl_qvalue,
    product_of_gaussians,
)
from torchrl_domino.objectives import PEARLLoss
from torchrl_domino.train import build_trainer
from torchrl_domino.training import checkpoint_path, make_env
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.transforms import PEARLPosterior
from torchrl_domino.transitions import transitions

OBS, ACT, LATENT = 3, 1, 2
ENVS = ["pendulum_m_l", "cartpole_swingup_f_l", "halfcheetah_m_d", "ant_m_d", "slim_humanoid_m_d",
        "hopper_m_d", "crippled_ant_m_d", "crippled_halfcheetah_m_d"]  # fmt: skip


def test_product_of_gaussians_matches_the_hand_computed_posterior():
    # factors N(1, 1), N(3, 1), and N(100, 0.01) masked out: precision 2, σ² = 1/2, μ = (1 + 3) / 2 = 2
    mu = torch.tensor([[[1.0, 0.0], [3.0, 4.0], [100.0, 100.0]]])  # [1, K=3, d=2]
    var = torch.tensor([[[1.0, 1.0], [1.0, 3.0], [0.01, 0.01]]])
    mask = torch.tensor([[True, True, False]])
    loc, post_var = product_of_gaussians(mu, var, mask)
    # dim 1: precisions 1 and 1/3 sum to 4/3, σ² = 3/4, μ = 3/4 · (0/1 + 4/3) = 1
    torch.testing.assert_close(loc, torch.tensor([[2.0, 1.0]]))
    torch.testing.assert_close(post_var, torch.tensor([[0.5, 0.75]]))
    # no valid factor: the prior N(0, I), as PEARL's clear_z
    loc, post_var = product_of_gaussians(mu, var, torch.zeros(1, 3, dtype=torch.bool))
    torch.testing.assert_close(loc, torch.zeros(1, 2))
    torch.testing.assert_close(post_var, torch.ones(1, 2))


def test_kl_to_the_standard_normal_matches_the_hand_computed_value():
    # ½ Σ_d (σ² + μ² − 1 − log σ²): dim 0 (μ=1, σ²=1) gives 0.5, dim 1 (μ=0, σ²=e) gives (e − 2)/2
    kl = kl_to_standard_normal(torch.tensor([[1.0, 0.0]]), torch.tensor([[1.0, math.e]]))
    torch.testing.assert_close(kl, torch.tensor([0.5 + (math.e - 2) / 2]))
    reference = torch.distributions.kl_divergence(
        torch.distributions.Normal(torch.tensor([1.0, 0.0]), torch.tensor([1.0, math.e]).sqrt()),
        torch.distributions.Normal(0.0, 1.0),
    ).sum()
    torch.testing.assert_close(kl[0], reference)


def _loss(kl_weight: float = 0.1) -> PEARLLoss:
    torch.manual_seed(0)
    spec = Bounded(-2.0, 2.0, shape=(ACT,))
    inference = make_pearl_inference(2 * OBS + ACT, LATENT, (16,))
    actor = make_actor(OBS, LATENT, spec, (16,))
    return PEARLLoss(inference, actor, make_pearl_qvalue(OBS, ACT, LATENT, (16,)), kl_weight=kl_weight)


def _batch(tasks: int = 3, context: int = 5, steps: int = 4) -> TensorDict:
    rl = TensorDict(
        {
            keys.OBSERVATION: torch.randn(tasks, steps, OBS),
            keys.ACTION: torch.rand(tasks, steps, ACT) * 4 - 2,
            "next": {
                keys.OBSERVATION: torch.randn(tasks, steps, OBS),
                "reward": torch.randn(tasks, steps, 1),
                "done": torch.zeros(tasks, steps, 1, dtype=torch.bool),
                "terminated": torch.zeros(tasks, steps, 1, dtype=torch.bool),
            },
        },
        batch_size=[tasks, steps],
    )
    return TensorDict(
        {
            CONTEXT_SET: torch.randn(tasks, context, 2 * OBS + ACT),
            CONTEXT_SET_MASK: torch.ones(tasks, context, dtype=torch.bool),
            "transitions": rl,
        },
        batch_size=[tasks],
    )


def _grads(loss: torch.Tensor, params: list[torch.nn.Parameter]) -> list[torch.Tensor | None]:
    return list(torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True))


def test_the_inference_network_learns_from_the_critic_and_the_kl_not_from_the_actor():
    loss = _loss()
    out = loss(_batch())
    inference = list(loss.inference.parameters())
    actor = list(loss.sac.actor_network_params.values(True, True))
    assert all(g is None or not g.any() for g in _grads(out["loss_actor"], inference))  # PEARL: z detached
    assert any(g is not None and g.abs().sum() > 0 for g in _grads(out["loss_qvalue"], inference))
    assert any(g is not None and g.abs().sum() > 0 for g in _grads(out["loss_kl"], inference))
    assert any(g is not None and g.abs().sum() > 0 for g in _grads(out["loss_actor"], actor))
    assert all(g is None or not g.any() for g in _grads(out["loss_qvalue"], actor))  # the target: no grad
    assert float(out["alpha"]) == pytest.approx(1.0)  # PEARL's fixed temperature


def test_the_kl_loss_is_beta_times_the_sum_over_settings():
    loss = _loss(kl_weight=0.5)
    batch = _batch(tasks=4)
    out = loss(batch)
    posterior = loss.inference(batch.select(CONTEXT_SET, CONTEXT_SET_MASK))
    kl = kl_to_standard_normal(posterior["z_loc"], posterior["z_var"])
    torch.testing.assert_close(out["loss_kl"], 0.5 * kl.sum())


def test_the_online_posterior_is_the_product_over_the_episode_so_far():
    torch.manual_seed(0)
    net = make_pearl_inference(2 * OBS + ACT, LATENT, (16,)).module
    env = TransformedEnv(
        make_env("domino_envs/Pendulum-m-l-v0", episode_len=10, history_len=1),
        PEARLPosterior(net),
        auto_unwrap=True,
    )
    env.set_seed(0)
    rollout = env.rollout(6)
    slots = transitions(rollout[keys.OBSERVATION], rollout[keys.ACTION], rollout["next", keys.OBSERVATION])
    with torch.no_grad():
        mu, var = net.factors(slots)  # [T, d]
        torch.testing.assert_close(rollout[keys.CONTEXT][0], torch.zeros(1, LATENT))  # t = 0: the prior
        for t in range(1, 6):
            loc, _ = product_of_gaussians(mu[:t], var[:t])
            torch.testing.assert_close(rollout[keys.CONTEXT][t, 0], loc)
    env.close()


def test_the_setting_replay_samples_within_a_setting_and_round_trips():
    replay = SettingReplay(capacity=20)
    for setting in (3, 7):
        steps = TensorDict({"x": torch.full((5, 1), float(setting))}, batch_size=[5])
        replay.add(steps, setting, recent=setting == 3)
    assert replay.settings() == [3]  # only 3 has recent (context) data
    generator = torch.Generator().manual_seed(0)
    sample = replay.sample(torch.tensor([7, 3]), 4, generator)
    assert sample.shape == (2, 4) and (sample["x"][0] == 7).all() and (sample["x"][1] == 3).all()
    replay.clear_recent(3)
    assert replay.settings() == []
    copy = SettingReplay(capacity=20)
    copy.load_state_dict(replay.state_dict())
    assert len(copy) == 10 and torch.equal(copy.rl[7], replay.rl[7])
    with pytest.raises(ValueError, match="would overwrite"):
        replay.add(TensorDict({"x": torch.zeros(11, 1)}, batch_size=[11]), 3, recent=True)


def test_the_pearl_recipe_composes_with_every_env_at_the_ppo_rows_budget():
    import gymnasium as gym

    from torchrl_domino.training.config.checks import group_options

    for env in group_options("env"):
        cfg = compose_config(["recipe=pearl", f"env={env}"])
        assert cfg.algo._target_.endswith("PEARLTrainer")
        assert cfg.env.episode_len == gym.spec(cfg.env.env_id).max_episode_steps  # full episodes, as PPO's
        frames = 500_000 if env in ("pendulum_m_l", "cartpole_swingup_f_l") else 5_000_000
        assert cfg.algo.total_frames == frames  # the PPO rows' budget
        pearl = (cfg.algo.latent_dim, cfg.algo.kl_weight, cfg.algo.reward_scale, cfg.algo.lr, cfg.algo.tau)
        assert pearl == (5, 0.1, 5.0, 3e-4, 0.005)  # PEARL's official defaults


@pytest.mark.parametrize("env", ENVS)
def test_the_pearl_smoke_budget_runs_on_every_env(env, tmp_path):
    cfg = compose_config(["recipe=pearl", "budget=smoke", "logger=none", "progress=false", f"env={env}"])
    trainer = build_trainer(cfg, tmp_path)
    results = trainer.train()
    assert trainer.counters.iterations >= 1 and trainer.counters.frames >= cfg.algo.total_frames
    assert [r.split for r in results] == ["train", "test", "test"]
    assert all(r.episode_len <= 20 and math.isfinite(r.episode_return) for r in results)


def test_a_resumed_pearl_run_continues_from_its_checkpoint(tmp_path, assert_same_state):
    overrides = ["recipe=pearl", "budget=smoke", "logger=none", "progress=false", "algo.total_frames=2500"]
    trainer = build_trainer(compose_config(overrides), tmp_path)
    trainer.train()
    done = dict(trainer.counters.__dict__)
    resumed = build_trainer(
        compose_config([*overrides[:-1], "algo.total_frames=2700"]), tmp_path, resuming=True
    )
    resumed.resume()
    assert resumed.counters.frames == done["frames"] and len(resumed.replay) == done["frames"]
    # the state itself, bit for bit: weights, optimizers, replay content, counters and RNG states
    assert_same_state(resumed.state_dict(), trainer.state_dict(), "state")
    resumed.train()
    assert resumed.counters.frames >= 2700 and resumed.counters.iterations > done["iterations"]
    assert len(resumed.counters.history) == len(done["history"]) + 1


def test_a_killed_pearl_run_resumes_to_the_state_of_an_uninterrupted_one(
    tmp_path, run_train, train_command, kill_after_first_checkpoint, assert_same_state, untimed_history
):
    # Pendulum's smoke pool is 122 settings x 20 steps = 2440 frames, then 80 frames an iteration:
    # evaluations (the resume points) at 2520, 2680, 2840 and 2920
    overrides = ["recipe=pearl", "budget=smoke", "logger=csv", "progress=false"]
    overrides += ["algo.total_frames=2920", "algo.eval_every=160"]
    reference_dir, run_dir = tmp_path / "uninterrupted", tmp_path / "killed"
    run_train(*overrides, f"hydra.run.dir={reference_dir}")
    killed_at = kill_after_first_checkpoint(train_command(*overrides, f"hydra.run.dir={run_dir}"), run_dir)
    assert 2520 <= killed_at["frames"] < 2920, f"killed after {killed_at['frames']} frames"

    run_train(f"resume={run_dir}")
    resumed = json.loads((run_dir / "results.json").read_text())
    reference = json.loads((reference_dir / "results.json").read_text())
    assert [h["frames"] for h in reference["history"]] == [2520, 2680, 2840, 2920]
    assert [h["frames"] for h in resumed["history"]] == [h["frames"] for h in reference["history"]]
    final, uninterrupted = (
        torch.load(checkpoint_path(d), weights_only=False) for d in (run_dir, reference_dir)
    )
    assert final["counters"]["updates"] == uninterrupted["counters"]["updates"] == 12
    # bit for bit: the networks (q, the actor, both Q-functions and their targets), Adam's moments, the
    # replay (every step collected after the resume included), every RNG state, and every evaluation's
    # numbers but the wall-clock times
    for key in ("loss_module", "optimizer", "replay", "rng"):
        assert_same_state(final[key], uninterrupted[key], key)
    assert_same_state(untimed_history(resumed), untimed_history(reference), "history")


def test_the_entry_point_writes_results_that_the_report_tables_beside_ppo(
    tmp_path, run_train, package_globals_pickled
):
    run_dir = tmp_path / "run"
    run_train("recipe=pearl", "budget=smoke", "logger=none", "progress=false", f"hydra.run.dir={run_dir}")
    assert package_globals_pickled(checkpoint_path(run_dir)) == set()  # loads whatever module moves
    summary = json.loads((run_dir / "results.json").read_text())
    assert summary["algo"] == "pearl" and summary["history"][-1]["frames"] == summary["frames"]
    from torchrl_domino.reporting.report import find_runs, report

    runs = find_runs([tmp_path])
    assert [run.label for run in runs] == ["PEARL"]
    assert "| pendulum_m_l | PEARL | 1 |" in report(runs)


def test_pearl_learns_to_beat_a_random_policy_on_an_easy_setting(tmp_path):
    """Pendulum-m-l at its nominal setting (mass 1, length 1) only, small networks, 2600 env steps and
    one gradient step per env step: the evaluated return rises above a random policy's in the same four
    episodes (the same seeds). About 50 s on one core; about -690 against -1190 when measured."""
    from torchrl_domino.training import DominoEnvFactory, PEARLTrainer
    from torchrl_domino.training.evaluation import rollout_first_episodes

    torch.manual_seed(0)
    nominal = {"mass": 1.0, "length": 1.0}
    factory = DominoEnvFactory(
        env_id="domino_envs/Pendulum-m-l-v0", episode_len=200, history_len=1, num_envs=1
    )
    trainer = PEARLTrainer(
        factory, None, tmp_path, total_frames=2600, hidden_sizes=(64, 64), encoder_hidden_sizes=(32,),
        meta_batch=1, batch_size=256, embedding_batch_size=64, tasks_per_iteration=1, initial_steps=200,
        prior_steps=200, posterior_steps=200, train_steps_per_iteration=400, lr=1e-3, eval_every=10**6,
        progress=False, train_settings=[nominal],  # the easy setting: one training setting
    )  # fmt: skip
    trainer.evaluated_settings = {"train": [nominal] * 4, "test": []}  # four evaluation episodes
    env = factory.evaluation_env([nominal] * 4)
    env.set_seed(trainer.seed + 1_000_003)  # the evaluation's seed: the same four initial states
    rollout, valid = rollout_first_episodes(env, None, 200, progress=False)  # None: random actions
    env.close()
    random_return = float((rollout["next", "reward"].squeeze(-1) * valid).sum(-1).mean())
    results = trainer.train()
    trained_return = sum(r.episode_return for r in results) / len(results)
    print(f"\nrandom {random_return:.0f}, PEARL after 2600 steps {trained_return:.0f}")
    assert trained_return > random_return + 200


def test_a_budget_whose_initial_pool_uses_up_the_frames_is_refused_in_one_line(tmp_path):
    cfg = compose_config(["recipe=pearl", "budget=cpu", "logger=none", "algo.total_frames=20000"])
    with pytest.raises(ValueError, match=r"total_frames=20000 leaves no iteration .* pool of 25000 steps"):
        build_trainer(cfg, tmp_path)
