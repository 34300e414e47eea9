"""PPO's running input normalisation and reward scaling: the statistics they merge, when they move, and
that the loss, the evaluation and the checkpoint see the same ones."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_domino.modules import RunningNormalizer, make_actor, make_critic, update_input_norms
from torchrl_domino.objectives import IterationKLPENPPOLoss
from torchrl_domino.train import build_trainer
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.ppo.return_scaling import ReturnScaler


def test_merged_batches_give_the_statistics_of_all_rows_at_once():
    data = torch.randn(300, 4) * torch.tensor([1.0, 5.0, 0.1, 20.0]) + torch.tensor([0.0, -3.0, 2.0, 100.0])
    merged = RunningNormalizer(4, clip=None)
    for chunk in data.split([7, 100, 1, 192]):
        merged.update(chunk)
    whole = RunningNormalizer(4, clip=None).update(data)
    torch.testing.assert_close(merged.mean, data.mean(0))
    torch.testing.assert_close(merged.std, data.std(0, correction=0))
    torch.testing.assert_close(merged(data), whole(data))
    assert float(merged.count) == 300


def test_the_normaliser_is_the_identity_before_its_first_update_and_clips_after():
    normaliser = RunningNormalizer(2, clip=10.0)
    x = torch.tensor([[3.0, -40.0]])
    assert torch.equal(normaliser(x), torch.tensor([[3.0, -10.0]]))
    normaliser.update(torch.tensor([[0.0, 1.0], [2.0, 1.0]]))  # the second feature is constant
    assert torch.equal(normaliser(torch.tensor([[1.0, 5.0]])), torch.tensor([[0.0, 4.0]]))
    assert torch.equal(normaliser(torch.tensor([[1000.0, 1.0]])), torch.tensor([[10.0, 0.0]]))


def test_the_return_scaler_divides_by_the_std_of_the_discounted_returns_reset_at_done():
    scaler = ReturnScaler(gamma=0.5)
    reward = torch.tensor([1.0, 2.0, 4.0, 8.0]).reshape(1, 4, 1)
    done = torch.tensor([False, True, False, False]).reshape(1, 4, 1)
    scaled = scaler(reward, done)
    returns = torch.tensor([1.0, 2.5, 4.0, 10.0])  # the episode ends after the second step
    std = returns.std(correction=0)
    torch.testing.assert_close(scaled, reward / std)
    assert scaler.scale == pytest.approx(float(std))
    # the last episode's return carries into the next batch of the stretch, and reset() forgets it
    scaler(torch.tensor([[[2.0]]]), torch.tensor([[[False]]]))
    torch.testing.assert_close(scaler._running_return, torch.tensor([[7.0]]))
    scaler.reset()
    scaler(torch.tensor([[[2.0]]]), torch.tensor([[[False]]]))
    torch.testing.assert_close(scaler._running_return, torch.tensor([[2.0]]))


def test_the_loss_module_sees_the_input_statistics_the_actor_and_critic_are_updated_with():
    actor = make_actor(3, 2, Bounded(-2.0, 2.0, shape=(1,)), normalize_inputs=True)
    critic = make_critic(3, 2, normalize_inputs=True)
    loss = IterationKLPENPPOLoss(actor, critic)
    batch = TensorDict(
        {"observation": torch.randn(64, 3) * 7 + 5, "context": torch.randn(64, 1, 2) * 3}, [64]
    )
    for network in (actor, critic):
        update_input_norms(network, batch)
    inputs = torch.cat([batch["observation"], batch["context"].flatten(-2)], -1)
    for name, value in loss.state_dict().items():
        if name.endswith("input_norm.mean"):
            torch.testing.assert_close(value, inputs.mean(0))
    with loss.critic_network_params.to_module(loss.critic_network):
        through_loss = loss.critic_network(batch.clone())["state_value"]
    torch.testing.assert_close(through_loss, critic(batch.clone())["state_value"])


def test_a_ppo_run_normalises_what_it_collected_and_logs_its_critics_fit(tmp_path, smoke):
    cfg = compose_config(["recipe=ppo_oracle", *smoke, "logger=none"])
    trainer = build_trainer(cfg, tmp_path)
    trainer.train()
    collected = trainer.counters.frames
    for network in (trainer.actor, trainer.critic):
        norms = [m for m in network.modules() if isinstance(m, RunningNormalizer)]
        assert len(norms) == 1 and float(norms[0].count) == collected
        assert norms[0].size == trainer.info.obs_dim + 1 * 2  # [s, c], the oracle's two confounders
    last = trainer.counters.history[-1]["scalars"]
    assert trainer.return_scaler.scale > 0 and last["train/reward_scale"] == trainer.return_scaler.scale
    assert last["train/explained_variance"] <= 1.0


def test_both_can_be_turned_off(tmp_path, smoke):
    overrides = [
        "recipe=ppo_none",
        *smoke,
        "logger=none",
        "algo.normalize_inputs=false",
        "algo.scale_rewards=false",
    ]
    trainer = build_trainer(compose_config(overrides), tmp_path)
    trainer.train()
    assert trainer.return_scaler is None and trainer.state_dict()["return_scaler"] is None
    assert not any(isinstance(m, RunningNormalizer) for m in trainer.actor.modules())
