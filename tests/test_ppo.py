"""algo=ppo: smoke runs with each encoder source and on every env, the context reaching the actor, the
frozen encoder, and kill-and-resume."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_domino.modules import make_actor
from torchrl_domino.train import build_trainer
from torchrl_domino.training import NonFiniteLossError, PPOTrainer, checkpoint_path
from torchrl_domino.training.config.checks import compose_config, group_options
from torchrl_domino.training.ppo.encoder_sources import load_encoder_from_run
from torchrl_domino.training.ppo.update import minibatch_buffer, minibatch_passes


@pytest.fixture(scope="module")
def model_based_run(tmp_path_factory, run_train, smoke) -> Path:
    run_dir = tmp_path_factory.mktemp("mb") / "run"
    run_train(*smoke, "loss=mino", f"hydra.run.dir={run_dir}")
    return run_dir


@pytest.mark.parametrize(
    ("overrides", "label"),
    [
        (["recipe=ppo_domino"], "ppo+domino"),  # the encoder (set) is pre-trained before PPO
        (["recipe=ppo_domino", "encoder=mlp"], "ppo+domino"),  # the paper's flat encoder, likewise
        (["recipe=ppo_none"], "ppo+none"),  # plain PPO
        ([], "ppo+run-encoder"),  # encoder=<run_dir>, filled in below
    ],
)
def test_a_smoke_ppo_run_with_each_encoder_source(
    overrides, label, model_based_run, tmp_path, smoke, run_train, package_globals_pickled
):
    if not overrides:
        overrides = ["recipe=ppo_mino", f"encoder={model_based_run}"]
    run_dir = tmp_path / "run"
    done = run_train(*overrides, *smoke, f"hydra.run.dir={run_dir}")
    first, machine, header = done.stdout.splitlines()[:3]
    assert first == f"run directory: {run_dir}"
    assert machine.startswith("machine: ")  # PPO chooses no compute dtype: no dtype line
    assert header.startswith(f"{label} on domino_envs/Pendulum-m-l-v0, budget smoke, seed 0: 4 updates")
    assert "split  setting  mass  length  return" in done.stdout and "MSE" not in done.stdout
    summary = json.loads((run_dir / "results.json").read_text())
    assert (summary["frames"], summary["updates"]) == (160, 4)  # 4 updates of 2 envs x 20 steps
    assert [entry["frames"] for entry in summary["history"]] == [40, 120, 160]
    assert package_globals_pickled(checkpoint_path(run_dir)) == set()  # loads whatever module moves


def test_an_encoder_from_another_env_is_refused(model_based_run, tmp_path, smoke, train_command):
    overrides = ["recipe=ppo_domino", f"encoder={model_based_run}", "env=cartpole_swingup_f_l", *smoke]
    done = subprocess.run(
        train_command(*overrides, f"hydra.run.dir={tmp_path / 'run'}"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode != 0
    assert done.stderr.strip().splitlines()[-1] == (
        f"error: encoder={model_based_run} was trained on domino_envs/Pendulum-m-l-v0; this recipe's env "
        "is domino_envs/CartPoleSwingUp-f-l-v0"
    )


def test_the_encoder_loaded_from_a_run_is_the_runs_own(model_based_run):
    from torchrl_domino.training.envs import env_info

    encoder, source = load_encoder_from_run(model_based_run, env_info("domino_envs/Pendulum-m-l-v0"))
    saved = torch.load(checkpoint_path(model_based_run), weights_only=False)["modules"]["context_encoder"]
    assert all(torch.equal(encoder.state_dict()[k], v) for k, v in saved.items())
    assert source["preset"] == "mino" and not any(p.requires_grad for p in encoder.parameters())


def test_the_context_reaches_the_actor():
    spec = Bounded(-2.0, 2.0, shape=(1,))
    actor = make_actor(obs_dim=3, context_size=20, action_spec=spec)
    obs = torch.randn(5, 3)
    first = actor(TensorDict({"observation": obs, "context": torch.randn(5, 2, 10)}, [5]))
    second = actor(TensorDict({"observation": obs, "context": torch.randn(5, 2, 10)}, [5]))
    assert not torch.allclose(first["loc"], second["loc"])
    assert not torch.allclose(first["scale"], second["scale"])


def test_the_encoder_stays_frozen_during_ppo(tmp_path, smoke):
    cfg = compose_config(["recipe=ppo_domino", *smoke])
    trainer = build_trainer(cfg, tmp_path)
    assert isinstance(trainer, PPOTrainer)
    before = {k: v.clone() for k, v in trainer.encoder.state_dict().items()}
    optimized = {id(p) for group in trainer.optimizer.param_groups for p in group["params"]}
    assert not optimized & {id(p) for p in trainer.encoder.parameters()}
    trainer.train()
    after = trainer.encoder.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert not any(p.requires_grad for p in trainer.encoder.parameters())


def test_the_kl_coefficient_adapts_once_per_iteration(tmp_path, smoke):
    cfg = compose_config(["recipe=ppo_none", *smoke])
    trainer = build_trainer(cfg, tmp_path)
    trainer.train()
    # λ starts at 1 and is doubled or halved at most once per update (Algorithm 2), never per minibatch
    exponent = math.log2(float(trainer.loss_module.beta))
    assert exponent == round(exponent) and abs(exponent) <= trainer.counters.updates == 4


def test_each_pass_of_an_update_draws_every_frame_once_in_its_minibatches():
    generator = torch.Generator().manual_seed(3)
    buffer = minibatch_buffer(frames=40, minibatches=4, generator=generator)
    frames = TensorDict({"frame": torch.arange(40)}, [40])

    def draw() -> list[torch.Tensor]:
        return [minibatch["frame"] for minibatch in minibatch_passes(buffer, frames, epochs=3)]

    start = generator.get_state()
    first = draw()
    assert [len(m) for m in first] == [10] * 12  # 3 passes x 4 minibatches
    for epoch in range(3):
        assert torch.equal(torch.cat(first[4 * epoch : 4 * epoch + 4]).sort().values, torch.arange(40))
    assert not torch.equal(torch.cat(first[:4]), torch.cat(first[4:8]))  # each pass reshuffles
    assert not torch.equal(torch.cat(first), torch.cat(draw()))  # the next update draws anew
    generator.set_state(start)  # the generator is all the state: the checkpoint's copy repeats it
    assert all(torch.equal(a, b) for a, b in zip(first, draw(), strict=True))


def test_a_nan_ppo_loss_stops_the_run_before_any_step(tmp_path, smoke):
    cfg = compose_config(["recipe=ppo_none", *smoke, "logger=none"])
    trainer = build_trainer(cfg, tmp_path)
    before = {k: v.clone() for k, v in trainer.loss_module.state_dict().items()}
    original = trainer.loss_module.forward
    trainer.loss_module.forward = lambda td: original(td).set("loss_critic", torch.tensor(float("nan")))
    with pytest.raises(NonFiniteLossError, match=r"^the PPO loss became nan after 0 frames; the run stopped"):
        trainer.train()
    assert all(torch.equal(v, before[k]) for k, v in trainer.loss_module.state_dict().items())
    assert not checkpoint_path(tmp_path).exists()  # the first checkpoint comes with the first evaluation


@pytest.mark.parametrize("env", group_options("env"))
def test_ppo_runs_on_every_env(env, tmp_path, smoke):
    cfg = compose_config(["recipe=ppo_domino", f"env={env}", *smoke, "logger=none", "env.num_envs=1"])
    trainer = build_trainer(cfg, tmp_path)
    results = trainer.train()
    assert trainer.counters.frames == 160 and len(results) == 3
    assert all(r.episode_len <= 20 and r.episode_return == r.episode_return for r in results)


def test_a_killed_ppo_run_resumes_to_the_state_of_an_uninterrupted_one(
    tmp_path, smoke, run_train, train_command, kill_after_first_checkpoint, assert_same_state, untimed_history
):
    overrides = ["recipe=ppo_none", *smoke, "algo.total_frames=800", "algo.eval_every=400"]
    # an interim evaluation first (one test setting), then full ones: the schedule resumes too
    overrides += ["algo.interim_eval_test_settings=1", "algo.full_eval_every=2", "algo.full_eval_last=1"]
    reference_dir, run_dir = tmp_path / "uninterrupted", tmp_path / "killed"
    run_train(*overrides, f"hydra.run.dir={reference_dir}")
    command = train_command(*overrides, f"hydra.run.dir={run_dir}")
    killed_at = kill_after_first_checkpoint(command, run_dir)["frames"]
    assert 40 <= killed_at < 800, f"killed after {killed_at} frames"

    run_train(f"resume={run_dir}")
    resumed = json.loads((run_dir / "results.json").read_text())
    reference = json.loads((reference_dir / "results.json").read_text())
    assert (resumed["frames"], resumed["updates"]) == (reference["frames"], reference["updates"]) == (800, 20)
    assert [h["frames"] for h in resumed["history"]] == [h["frames"] for h in reference["history"]]
    assert [h["scalars"]["eval/full"] for h in resumed["history"]] == [0.0, 1.0, 1.0]
    # the evaluations the checkpoint carried over are the uninterrupted run's, to the bit
    carried = sum(h["frames"] <= killed_at for h in reference["history"])
    assert carried >= 1
    assert_same_state(untimed_history(resumed)[:carried], untimed_history(reference)[:carried], "history")
    final, uninterrupted = (
        torch.load(checkpoint_path(d), weights_only=False) for d in (run_dir, reference_dir)
    )
    assert final["loss_module"] and final["optimizer"]["state"]  # something to compare
    # the state, bit for bit: the actor-critic's weights (and the KL coefficient and the input
    # normalisers' statistics, buffers of the loss module), the reward scaler's statistics, Adam's
    # moments and steps, the torch RNGs (global, the minibatch sampler's) left for a next update, numpy's
    # and python's global ones, and every evaluation's numbers but the wall-clock times, the last one's
    # (the table's) included.
    for key in ("encoder", "loss_module", "optimizer", "return_scaler"):
        assert_same_state(final[key], uninterrupted[key], key)
    assert_same_state(final["rng"], uninterrupted["rng"], "rng")
    assert_same_state(untimed_history(resumed), untimed_history(reference), "history")
