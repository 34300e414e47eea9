"""The swap-a-module contract: a user's encoder with only the documented keys, shapes and
``.module(history, mask)`` works in a plain script and in the recipes (model-based and PPO)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from user_encoder import GRUContextEncoder

from torchrl_domino.data import ContextBatchSampler
from torchrl_domino.modules import context_shape
from torchrl_domino.objectives import build_context_model
from torchrl_domino.planners import CEMPlanner
from torchrl_domino.probing import collect_random_episodes
from torchrl_domino.train import build_trainer
from torchrl_domino.training import ContextModelUpdater, fit_normalizers
from torchrl_domino.training.config_checks import compose_config
from torchrl_domino.training.envs import env_info

PENDULUM = "domino_envs/Pendulum-m-l-v0"
USER_ENCODER = "encoder._target_=user_encoder.GRUContextEncoder"


def test_the_user_encoder_has_no_optional_attribute():
    encoder = GRUContextEncoder(3, 1, num_contexts=2, context_dim=4)
    for name in ("num_contexts", "context_dim", "history_len", "fit_normalizer"):
        assert not hasattr(encoder, name), name
    assert context_shape(encoder, history_len=10, transition_dim=7) == (2, 4)  # read off one forward


def test_a_user_encoder_in_a_plain_script():
    model = build_context_model(
        "domino", 3, 1, 2, encoder_factory=lambda o, a, num_contexts: GRUContextEncoder(o, a, num_contexts)
    )
    assert model.dynamics.context_size == 2 * 10  # sized from the encoder's output
    data = collect_random_episodes(PENDULUM, num_episodes=4, episode_len=30)
    fit_normalizers(model, data, history_len=10)  # skips the encoder it cannot fit
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(len(data)))
    buffer.extend(data)
    sampler = ContextBatchSampler(buffer, num_negatives=3, batch_size=16)
    before = [p.clone() for p in model.context_encoder.parameters()]
    losses = ContextModelUpdater(model, lr=1e-3).step(sampler.sample())
    assert set(losses) == {"loss_infonce", "loss_prediction"}
    assert all(not torch.equal(b, p) for b, p in zip(before, model.context_encoder.parameters(), strict=True))

    info = env_info(PENDULUM)
    planner = CEMPlanner(
        model.dynamics,
        info.reward_fn,
        torch.tensor(info.action_low),
        torch.tensor(info.action_high),
        context_encoder=model.context_encoder,
        horizon=3,
        population=8,
        num_elites=2,
        iterations=1,
    )
    step = TensorDict(
        {
            "observation": torch.zeros(2, 3),
            "history": torch.randn(2, 10, 7),
            "history_mask": torch.ones(2, 10, dtype=torch.bool),
        },
        batch_size=[2],
    )
    assert planner(step)["action"].shape == (2, 1)


@pytest.mark.parametrize("recipe", ["mb_domino", "ppo_domino"])
def test_a_user_encoder_in_a_recipe(recipe, tmp_path):
    cfg = compose_config([f"recipe={recipe}", "budget=smoke", "logger=none", "progress=false", USER_ENCODER])
    torch.manual_seed(0)
    trainer = build_trainer(cfg, tmp_path)
    results = trainer.train()
    assert len(results) == 3 and all(torch.isfinite(torch.tensor(r.episode_return)) for r in results)
    encoder = trainer.model.context_encoder if recipe.startswith("mb") else trainer.encoder
    assert isinstance(encoder, GRUContextEncoder)
