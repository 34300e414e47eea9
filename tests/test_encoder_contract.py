"""The swap-a-module contract: a user's encoder with only the documented keys, shapes and
``.module(history, mask)`` works in a plain script and in the recipes (model-based and PPO)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from user_encoder import GRUContextEncoder

from torchrl_domino.analysis.probing import collect_random_episodes
from torchrl_domino.data import ContextBatchSampler
from torchrl_domino.modules import context_shape
from torchrl_domino.objectives import build_context_model
from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.train import build_trainer
from torchrl_domino.training import ContextModelUpdater, fit_normalizers
from torchrl_domino.training.config.checks import compose_config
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
    assert {"loss_infonce", "loss_prediction", "grad_norm_infonce", "grad_norm_prediction"} <= set(losses)
    assert all(not torch.equal(b, p) for b, p in zip(before, model.context_encoder.parameters(), strict=True))

    info = env_info(PENDULUM)
    planner = ContextCEMPlanner(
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


def test_the_oracle_reads_the_true_confounders_scaled_to_the_train_range():
    from torchrl_domino.modules import OracleContextEncoder

    oracle = OracleContextEncoder(3, 1, env_id=PENDULUM)
    train = torch.tensor([[0.75, 0.75], [1.25, 1.25], [1.0, 1.0]])  # Pendulum's train ranges' ends
    context = oracle(TensorDict({"confounders": train}, batch_size=[3]))["context"]
    assert torch.allclose(context, torch.tensor([[[-1.0, -1.0]], [[1.0, 1.0]], [[0.0, 0.0]]]))
    assert (oracle.num_contexts, oracle.context_dim) == (1, 2) and not list(oracle.parameters())
    with pytest.raises(ValueError, match="preset 'oracle' reads the true confounders"):
        build_context_model("oracle", 3, 1, 2)


@pytest.mark.parametrize("recipe", ["mb_oracle", "ppo_oracle"])
def test_the_oracle_recipes_run(recipe, tmp_path):
    cfg = compose_config([f"recipe={recipe}", "budget=smoke", "logger=none", "progress=false"])
    torch.manual_seed(0)
    trainer = build_trainer(cfg, tmp_path)
    results = trainer.train()
    assert len(results) == 3
    if recipe.startswith("mb"):  # the dynamics read the true confounders: [-1, 1] over the train range
        assert trainer.model.dynamics.context_size == 2 and trainer.model.context_encoder.context_dim == 2


def test_random_episodes_of_a_mujoco_env_are_float32_as_the_models_take_them():
    data = collect_random_episodes("domino_envs/HalfCheetah-m-d-v0", num_episodes=2, episode_len=5)
    assert data["observation"].dtype == data["next", "observation"].dtype == torch.float32
