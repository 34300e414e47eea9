"""encoder=set: the permutation-invariant context encoder (a shared MLP per transition, pooled over the
valid slots), its invariances, its gradients in the losses, and a supervised read-out of a gain."""

from __future__ import annotations

import pytest
import torch

from torchrl_domino.modules import ContextEncoder, TrajectoryEncoder
from torchrl_domino.objectives import build_context_model

OBS, ACT, H = 3, 1, 10
D = 2 * OBS + ACT


def make_encoder(pooling: str = "mean", **kwargs) -> ContextEncoder:
    torch.manual_seed(0)
    return ContextEncoder(OBS, ACT, H, num_contexts=2, architecture="set", pooling=pooling, **kwargs)


def histories(batch: int = 16, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    history = torch.randn(batch, H, D, generator=g)
    mask = torch.rand(batch, H, generator=g) > 0.3
    return history, mask


@pytest.mark.parametrize("pooling", ["mean", "attention"])
def test_a_permuted_history_gives_the_same_context(pooling):
    encoder = make_encoder(pooling)
    history, mask = histories()
    order = torch.randperm(H)
    context = encoder.module(history, mask)
    assert context.shape == (16, 2, 10)
    assert torch.allclose(encoder.module(history[:, order], mask[:, order]), context, atol=1e-5)


@pytest.mark.parametrize("pooling", ["mean", "attention"])
def test_a_masked_slot_does_not_matter_and_an_empty_history_is_defined(pooling):
    encoder = make_encoder(pooling)
    history, mask = histories()
    noisy = torch.where(mask.unsqueeze(-1), history, 1e3 * torch.randn_like(history))
    assert torch.allclose(encoder.module(noisy, mask), encoder.module(history, mask), atol=1e-5)
    empty = torch.zeros_like(mask)
    context = encoder.module(history, empty)
    assert torch.isfinite(context).all()
    assert torch.allclose(context, encoder.module(torch.randn_like(history), empty))  # all alike
    context.sum().backward()  # and its gradients are finite
    assert all(torch.isfinite(p.grad).all() for p in encoder.parameters() if p.grad is not None)


def test_the_pooling_span_is_the_history_length():
    short, long = make_encoder(), ContextEncoder(OBS, ACT, 3 * H, num_contexts=2, architecture="set")
    assert sum(p.numel() for p in short.parameters()) == sum(p.numel() for p in long.parameters())
    history, mask = histories()
    long.load_state_dict(short.state_dict())
    padded = torch.cat([torch.zeros(16, 2 * H, D), history], dim=1)
    padded_mask = torch.cat([torch.zeros(16, 2 * H, dtype=torch.bool), mask], dim=1)
    assert torch.allclose(long.module(padded, padded_mask), short.module(history, mask), atol=1e-5)


def test_gradients_reach_the_parts_they_reached_with_the_flat_encoder(make_batch):
    model = build_context_model(
        "domino",
        OBS,
        ACT,
        num_confounders=2,
        encoder_factory=lambda o, a, num_contexts: ContextEncoder(
            o, a, H, num_contexts=num_contexts, architecture="set"
        ),
    )
    assert model.trajectory_encoder.module.body.__class__.__name__ == "SetHistoryBody"  # h_w follows
    batch = make_batch()
    infonce = model.loss.infonce_loss(batch)["loss_infonce"]
    prediction = model.loss.prediction_loss(batch)["loss_prediction"]
    parts = {
        "encoder": list(model.context_encoder.parameters()),
        "trajectory": list(model.trajectory_encoder.parameters()),
        "dynamics": list(model.dynamics.parameters()),
    }

    def reached(loss, part):
        grads = torch.autograd.grad(loss, parts[part], retain_graph=True, allow_unused=True)
        return any(g is not None and g.abs().sum() > 0 for g in grads)

    assert reached(infonce, "encoder") and reached(infonce, "trajectory") and not reached(infonce, "dynamics")
    assert reached(prediction, "encoder") and reached(prediction, "dynamics")
    assert not reached(prediction, "trajectory")


def test_the_set_encoder_reads_a_gain_that_each_transition_reveals():
    """A synthetic linear system s' = s + gain·a: each slot's Δs / a gives the gain. Trained on the
    true gain (supervised), the set encoder reads it off held-out histories with R² >= 0.9."""
    g = torch.Generator().manual_seed(0)

    def gain_histories(n: int):
        gain = 0.5 + 1.5 * torch.rand(n, 1, 1, generator=g)
        state = torch.randn(n, H, 1, generator=g)
        action = torch.randn(n, H, 1, generator=g)
        delta = gain * action + 0.01 * torch.randn(n, H, 1, generator=g)
        mask = torch.arange(H).expand(n, H) >= torch.randint(0, H - 2, (n, 1), generator=g)  # >= 3 valid
        return torch.cat([state, action, delta], dim=-1), mask, gain.reshape(n)

    torch.manual_seed(0)
    encoder = ContextEncoder(1, 1, H, num_contexts=1, context_dim=1, architecture="set")
    train_history, train_mask, train_gain = gain_histories(4096)
    encoder.fit_normalizer(train_history, train_mask)
    optimizer = torch.optim.Adam(encoder.parameters(), lr=3e-3)
    for _ in range(400):
        rows = torch.randint(0, 4096, (256,), generator=g)
        predicted = encoder.module(train_history[rows], train_mask[rows]).reshape(-1)
        loss = (predicted - train_gain[rows]).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    test_history, test_mask, test_gain = gain_histories(1024)
    with torch.no_grad():
        predicted = encoder.module(test_history, test_mask).reshape(-1)
    r2 = 1 - (predicted - test_gain).pow(2).sum() / (test_gain - test_gain.mean()).pow(2).sum()
    print(f"\nheld-out R² of the gain: {r2:.3f}")
    assert r2 >= 0.9


def test_the_trajectory_encoder_takes_the_same_architecture():
    encoder = TrajectoryEncoder(OBS, ACT, segment_len=H, architecture="set", pooling="attention")
    history, mask = histories()
    assert encoder.module(history, mask).shape == (16, 10)
    with pytest.raises(ValueError, match="architecture='gru' is not allowed; choose one of mlp, set"):
        TrajectoryEncoder(OBS, ACT, architecture="gru")
