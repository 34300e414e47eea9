"""Each fast path of the update step against its reference: the plain-PyTorch step of
``benchmarks/train_step.py``, the one-call encoding in the InfoNCE loss, and bfloat16 autocast."""

import copy

import pytest
import torch

from torchrl_domino.benchmarking.train_step import PlainStep, build, check_agreement, raw_batch
from torchrl_domino.training import ContextModelUpdater


@pytest.mark.parametrize("encoder", ["mlp", "set"])
def test_our_losses_are_the_hand_written_ones(encoder):
    model, sampler = build("HalfCheetah-m-d-v0", encoder, seed=0)
    assert check_agreement(model, PlainStep(model), sampler.sample()) < 1e-5


@pytest.mark.parametrize("encoder", ["mlp", "set"])
def test_a_step_of_ours_moves_the_weights_as_the_plain_step_does(encoder):
    model, sampler = build("HalfCheetah-m-d-v0", encoder, seed=0)
    plain = PlainStep(model)
    batch = sampler.sample()
    ContextModelUpdater(model, 1e-4).step(batch)
    plain.step(raw_batch(batch))
    ours = dict(model.dynamics.named_parameters()) | dict(model.context_encoder.named_parameters())
    theirs = dict(plain.net.named_parameters()) | {
        f"module.{name}": p for name, p in plain.encoder.named_parameters()
    }
    for name, parameter in ours.items():
        key = name.removeprefix("module.") if name.startswith("module.core") else name
        torch.testing.assert_close(parameter, theirs[key], rtol=1e-4, atol=1e-6, msg=name)


def test_the_one_call_encoding_gives_the_separate_calls_estimates():
    model, sampler = build("HalfCheetah-m-d-v0", "set", seed=1)
    loss = model.loss.infonce_loss
    batch = sampler.sample()
    with torch.no_grad():
        out = loss(batch)
        context = loss.context_encoder.module(batch["history"], batch["history_mask"])
        trajectory = loss.context_trajectory_terms(context, batch)
        cross = loss.cross_context_terms(context, batch)
    floored = cross * (cross.mean(0) > 0)
    expected = (-trajectory.sum(-1) + floored.sum((-2, -1))).mean()
    torch.testing.assert_close(out["loss_infonce"], expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out["infonce_cross"], cross.mean(0), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("encoder", ["mlp", "set"])
def test_bfloat16_autocast_stays_within_tolerance_of_float32(encoder):
    """Stated tolerance: each loss within 5 % (InfoNCE within 0.05 nats per head) of float32's on
    the same weights and batch, and 30 steps of training lower both losses as float32 does."""
    model, sampler = build("HalfCheetah-m-d-v0", encoder, seed=2)
    half = copy.deepcopy(model)
    full_updater = ContextModelUpdater(model, 1e-3)
    half_updater = ContextModelUpdater(half, 1e-3, compute_dtype="bfloat16")
    batches = [sampler.sample() for _ in range(30)]
    full = [full_updater.step(batch) for batch in batches]
    halves = [half_updater.step(batch) for batch in batches]
    first_full, first_half = full[0], halves[0]
    assert abs(first_half["loss_prediction"] - first_full["loss_prediction"]) <= 0.05 * abs(
        first_full["loss_prediction"]
    )
    assert abs(first_half["loss_infonce"] - first_full["loss_infonce"]) <= 0.05 * 2  # N = 2 heads
    for losses in (full, halves):  # both train: the last 5 steps' mean is below the first 5's
        for name in ("loss_prediction", "loss_infonce"):
            assert sum(s[name] for s in losses[-5:]) < sum(s[name] for s in losses[:5]), name
    late_full = sum(s["loss_prediction"] for s in full[-5:]) / 5
    late_half = sum(s["loss_prediction"] for s in halves[-5:]) / 5
    assert abs(late_half - late_full) <= 0.1 * abs(late_full) + 0.05


def test_a_bad_compute_dtype_is_refused_by_name():
    model, _ = build("HalfCheetah-m-d-v0", "mlp", seed=0)
    with pytest.raises(ValueError, match="compute_dtype='bf16' is not allowed; choose one of auto, float32"):
        ContextModelUpdater(model, 1e-3, compute_dtype="bf16")


def test_the_sampler_names_each_slot_by_its_stored_transition():
    _, sampler = build("HalfCheetah-m-d-v0", "set", seed=3)
    storage = sampler.replay_buffer[:]
    stored = torch.cat(
        [
            storage["observation"],
            storage["action"],
            storage["next", "observation"] - storage["observation"],
        ],
        dim=-1,
    )
    batch = sampler.sample()
    for key in ("", "positive", "negatives", "same_episode", "other_episodes"):
        sub = batch if key == "" else batch[key]
        history, mask, slots = sub["history"], sub["history_mask"], sub["history_slots"]
        assert torch.equal(slots >= 0, mask), key  # -1 exactly where masked
        torch.testing.assert_close(history[mask], stored[slots[mask]], msg=key)


def test_sharing_repeated_slots_changes_neither_the_loss_nor_its_gradients():
    model, sampler = build("HalfCheetah-m-d-v0", "set", seed=4)
    batch = sampler.sample()
    without = batch.exclude(*[key for key in batch.keys(True) if "history_slots" in str(key)])
    assert "history_slots" not in str(list(without.keys(True)))
    loss = model.loss.infonce_loss
    results = []
    for data in (batch, without):
        loss.zero_grad()
        value = loss(data)["loss_infonce"]
        value.backward()
        grads = [p.grad.clone() for p in loss.context_encoder.parameters() if p.grad is not None]
        results.append((value.detach(), grads))
    (shared, shared_grads), (plain, plain_grads) = results
    torch.testing.assert_close(shared, plain, rtol=1e-5, atol=1e-5)
    for a, b in zip(shared_grads, plain_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_the_update_step_takes_the_loss_weights_from_the_loss():
    """``DominoLoss`` is the weights' one home: the step's losses are its weighted entries."""
    model, sampler = build("HalfCheetah-m-d-v0", "mlp", seed=0)
    model.loss.infonce_weight, model.loss.prediction_weight = 0.25, 2.0
    batch = sampler.sample()
    with torch.no_grad():
        expected = model.loss(batch)
    out = ContextModelUpdater(model, lr=0.0).step(batch)  # lr 0: the second loss sees the same weights
    assert out["loss_infonce"] == pytest.approx(float(expected["loss_infonce"]), rel=1e-6)
    assert out["loss_prediction"] == pytest.approx(float(expected["loss_prediction"]), rel=1e-6)
    unweighted = model.loss.infonce_loss(batch)["loss_infonce"]
    assert float(expected["loss_infonce"]) == pytest.approx(0.25 * float(unweighted), rel=1e-6)
