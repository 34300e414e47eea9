"""info_nce, the decomposed InfoNCE, the prediction loss, DominoLoss and the presets."""

from __future__ import annotations

import math

import pytest
import torch

from torchrl_domino.modules import ContextEncoder, ContextualDynamics, TrajectoryEncoder
from torchrl_domino.objectives import (
    PRESETS,
    DecomposedInfoNCELoss,
    DominoLoss,
    PredictionLoss,
    build_context_model,
    get_preset,
)
from torchrl_domino.objectives.functional import info_nce

OBS, ACT, H, NEG = 3, 1, 10, 7  # the sizes of conftest's make_batch: obs, action, history, negatives
CONTRASTIVE = ("positive", "negatives", "same_episode", "other_episodes")  # its sub-batches


# ------------------------------------------------------------------ functional core


def test_info_nce_hand_computed_three_candidates():
    query = torch.tensor([[1.0, 0.0]])
    positive = torch.tensor([[2.0, 0.0]])  # cos = 1
    negatives = torch.tensor([[[0.0, 3.0], [-1.0, 0.0]]])  # cos = 0, -1
    temperature = 0.5
    psi = [1 / temperature, 0.0, -1 / temperature]
    expected = psi[0] - math.log(sum(math.exp(p) for p in psi) / 3)
    got = info_nce(query, positive, negatives, temperature)
    assert got.shape == (1,)
    assert got.item() == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("temperature", [0.004, 0.1, 1.0])
def test_info_nce_never_exceeds_log_k(temperature):
    g = torch.Generator().manual_seed(1)
    query = torch.randn(64, 10, generator=g)
    negatives = torch.randn(64, 15, 10, generator=g)
    for positive in (query.clone(), torch.randn(64, 10, generator=g)):
        estimate = info_nce(query, positive, negatives, temperature)
        assert (estimate <= math.log(16) + 1e-5).all()
    # The ceiling is reached when the positive dominates.
    assert info_nce(query, query, -query[:, None].expand(-1, 15, -1), 0.01).min() == pytest.approx(
        math.log(16), abs=1e-4
    )


def test_info_nce_symmetric_under_permuting_negatives():
    g = torch.Generator().manual_seed(2)
    query, positive = torch.randn(16, 10, generator=g), torch.randn(16, 10, generator=g)
    negatives = torch.randn(16, 9, 10, generator=g)
    permuted = negatives[:, torch.randperm(9, generator=g)]
    assert torch.allclose(
        info_nce(query, positive, negatives, 0.1), info_nce(query, positive, permuted, 0.1), atol=1e-6
    )
    with pytest.raises(ValueError, match="temperature"):
        info_nce(query, positive, negatives, 0.0)


# ------------------------------------------------------------------ decomposed InfoNCE


def make_infonce(num_contexts: int, cross_estimator: str = "paper", **kwargs) -> DecomposedInfoNCELoss:
    torch.manual_seed(0)
    return DecomposedInfoNCELoss(
        ContextEncoder(OBS, ACT, H, num_contexts=num_contexts),
        TrajectoryEncoder(OBS, ACT),
        cross_estimator=cross_estimator,
        **kwargs,
    )


def test_decomposed_infonce_is_eq6(make_batch):
    loss = make_infonce(num_contexts=3)
    batch = make_batch()
    out = loss(batch)
    context = loss.context_encoder.module(batch["history"], batch["history_mask"])
    trajectory = loss.context_trajectory_terms(context, batch)  # [B, N]
    cross = loss.cross_context_terms(context, batch)  # [B, N, N]
    assert torch.equal(torch.diagonal(cross, dim1=-2, dim2=-1), torch.zeros(8, 3))
    expected = -(trajectory.sum(-1) - cross.sum((-2, -1))).mean()
    assert out["loss_infonce"].item() == pytest.approx(expected.item(), rel=1e-5)
    assert out["infonce_trajectory"].shape == (3,)
    assert out["infonce_cross"].shape == (3, 3)
    assert out["log_k"].item() == pytest.approx(math.log(NEG + 1))
    assert (out["infonce_trajectory"] <= out["log_k"] + 1e-5).all()
    # A cross term by hand: head 0 vs head 2.
    same = loss.context_encoder.module(
        batch["same_episode", "history"], batch["same_episode", "history_mask"]
    )
    others = loss.context_encoder.module(
        batch["other_episodes", "history"], batch["other_episodes", "history_mask"]
    )
    by_hand = info_nce(context[:, 0], same[:, 2], others[:, :, 2], 0.1)
    assert torch.allclose(cross[:, 0, 2], by_hand, atol=1e-6)


@pytest.mark.parametrize("reduction", ["mean", "sum", "none"])
def test_the_floor_estimator_clamps_each_batch_mean_cross_estimate_at_zero(reduction, make_batch):
    paper, floor = make_infonce(3, "paper"), make_infonce(3, "floor", reduction=reduction)
    batch = make_batch(batch=64)
    context = paper.context_encoder.module(batch["history"], batch["history_mask"])
    trajectory = paper.context_trajectory_terms(context, batch)
    cross = paper.cross_context_terms(context, batch)
    kept = cross * (cross.mean(0) > 0)
    per_sample = -trajectory.sum(-1) + kept.sum((-2, -1))
    got = floor(batch)["loss_infonce"]
    expected = {"mean": per_sample.mean(), "sum": per_sample.sum(), "none": per_sample}[reduction]
    assert torch.allclose(got, expected, atol=1e-5)
    assert torch.allclose(  # for the mean: -Σ I(c_i; T) + Σ_{i≠j} max(mean_b I(c_i; c_j), 0)
        floor.__class__(paper.context_encoder, paper.trajectory_encoder, cross_estimator="floor")(batch)[
            "loss_infonce"
        ],
        -trajectory.sum(-1).mean() + cross.mean(0).clamp_min(0).sum(),
        atol=1e-5,
    )


def test_floored_keeps_the_pairs_with_a_positive_batch_mean():
    from torchrl_domino.objectives.cross_estimators import floored

    cross = torch.tensor([[[0.0, 2.0], [-3.0, 0.0]], [[0.0, -1.0], [1.0, 0.0]]])  # means: 0.5, -1
    assert torch.equal(floored(cross), torch.tensor([[[0.0, 2.0], [0.0, 0.0]], [[0.0, -1.0], [0.0, 0.0]]]))
    assert floored(cross).mean(0).sum() == cross.mean(0).clamp_min(0).sum()


def test_the_none_estimator_drops_the_cross_terms(make_batch):
    loss = make_infonce(3, "none")
    batch = make_batch()
    context = loss.context_encoder.module(batch["history"], batch["history_mask"])
    expected = -loss.context_trajectory_terms(context, batch).sum(-1).mean()
    assert loss(batch)["loss_infonce"].item() == pytest.approx(expected.item(), rel=1e-5)
    with pytest.raises(ValueError, match="cross_estimator='clubs' is not allowed; choose one of paper,"):
        make_infonce(3, "clubs")


def club_batch_with_dependent_heads(dependent: bool, generator: torch.Generator, batch: int = 128):
    """Contexts [B, 2, m]: head 1 copies head 0 (dependent) or is drawn independently of it."""
    head0 = torch.randn(batch, 4, generator=generator)
    head1 = head0.clone() if dependent else torch.randn(batch, 4, generator=generator)
    return torch.stack([head0, head1], dim=1)


def test_club_reads_dependence_as_positive_and_independence_as_about_zero():
    """CLUB's minimum is independence: with a fitted critic, copied heads score high, independent
    ones about 0 on fresh samples (unlike the InfoNCE lower bound, which minimisation drives below 0)."""
    from torchrl_domino.objectives.cross_estimators import PairwiseGaussianCritic, club_terms

    estimates = {}
    for dependent in (True, False):
        torch.manual_seed(0)
        g = torch.Generator().manual_seed(3)
        critic = PairwiseGaussianCritic(num_contexts=2, context_dim=4)
        optimizer = torch.optim.Adam(critic.parameters(), lr=3e-3)
        for _ in range(200):  # fit q(c_j | c_i) by maximum likelihood, on fresh draws
            _, nll = club_terms(critic, club_batch_with_dependent_heads(dependent, g))
            optimizer.zero_grad()
            nll.mean().backward()
            optimizer.step()
        cross, _ = club_terms(critic, club_batch_with_dependent_heads(dependent, g, batch=512))
        estimates[dependent] = cross[:, 0, 1].mean().item()
    assert estimates[True] > 1.0 and abs(estimates[False]) < 0.1 * estimates[True]


def test_club_gradients_reach_the_encoder_from_the_estimate_and_the_critic_from_its_nll(make_batch):
    loss = make_infonce(2, "club")
    batch = make_batch(batch=32)
    out = loss(batch)
    assert set(out.keys()) >= {"loss_infonce", "loss_cross_critic"}
    encoder_params = list(loss.context_encoder.parameters())
    critic_params = list(loss.cross_critic.parameters())
    grads = torch.autograd.grad(out["loss_cross_critic"], encoder_params + critic_params, allow_unused=True)
    assert all(g is None for g in grads[: len(encoder_params)])  # the critic's loss never moves g_φ
    assert any(g is not None and g.abs().sum() > 0 for g in grads[len(encoder_params) :])
    grads = torch.autograd.grad(out["loss_infonce"], critic_params, allow_unused=True)
    assert all(g is None for g in grads)  # the encoder's estimate never moves the critic
    assert out["infonce_cross"].shape == (2, 2) and out["infonce_cross"][0, 0] == 0


def test_one_context_reduces_to_mino(make_batch):
    loss = make_infonce(num_contexts=1)
    batch = make_batch()
    del batch["same_episode"], batch["other_episodes"]  # MINO needs no c_j pairs
    out = loss(batch)
    context = loss.context_encoder.module(batch["history"], batch["history_mask"])
    positive = loss.trajectory_encoder.module(batch["positive", "history"], batch["positive", "history_mask"])
    negatives = loss.trajectory_encoder.module(
        batch["negatives", "history"], batch["negatives", "history_mask"]
    )
    mino = -info_nce(context[:, 0], positive, negatives, 0.004).mean()
    assert out["loss_infonce"].item() == pytest.approx(mino.item(), rel=1e-5)
    assert out["infonce_cross_sum"].item() == 0.0
    preset = get_preset("mino")
    assert preset.num_contexts == 1 and preset.use_infonce


def grads_of(module) -> list[bool]:
    return [p.grad is not None and bool(p.grad.abs().sum() > 0) for p in module.parameters()]


def test_gradients_reach_only_the_parameters_they_should(make_batch):
    model = build_context_model("domino", OBS, ACT, num_confounders=2)
    batch = make_batch()
    out = model.loss(batch)

    out["loss_infonce"].backward(retain_graph=True)
    assert all(grads_of(model.context_encoder))
    assert all(grads_of(model.trajectory_encoder))
    assert not any(grads_of(model.dynamics))

    for module in (model.context_encoder, model.trajectory_encoder, model.dynamics):
        module.zero_grad(set_to_none=True)
    out["loss_prediction"].backward()
    assert any(grads_of(model.context_encoder))
    assert any(grads_of(model.dynamics))
    assert not any(grads_of(model.trajectory_encoder))


# ------------------------------------------------------------------ prediction loss


def constant_head_dynamics(values: list[float]) -> ContextualDynamics:
    """Head k predicts the normalised change ``values[k]`` everywhere, with unit variance."""
    dynamics = ContextualDynamics(OBS, ACT, context_size=10, context_mode="input", num_heads=len(values))
    heads = dynamics.module.core.heads
    with torch.no_grad():
        heads.weight.zero_()
        out = heads.bias.view(len(values), 2, OBS)
        out[:, 0] = torch.tensor(values)[:, None]
        out[:, 1] = 0.0  # raw log-variance 0
    return dynamics


@pytest.mark.parametrize("best", [0, 1, 2])
def test_multiple_choice_trains_only_the_lowest_error_head(best, make_batch):
    values = [-1.0, 0.0, 1.0]
    dynamics = constant_head_dynamics(values)
    encoder = ContextEncoder(OBS, ACT, H, num_contexts=1)
    loss = PredictionLoss(dynamics, encoder, multiple_choice=True, log_var_penalty=0.0)
    batch = make_batch()
    # Targets equal to head `best`'s prediction: normalised delta = values[best].
    batch["window", "next_observation"] = batch["window", "observation"] + values[best]
    out = loss(batch)
    expected = torch.zeros(3)
    expected[best] = 1.0
    assert torch.equal(out["chosen_head_histogram"], expected)
    assert out["prediction_mse_per_head"].argmin().item() == best
    out["loss_prediction"].backward()
    bias_grad = dynamics.module.core.heads.bias.grad.view(3, 2, OBS)
    for head in range(3):
        assert bool(bias_grad[head].abs().sum() > 0) == (head == best)

    # All-heads mode trains every head.
    dynamics.zero_grad(set_to_none=True)
    loss.multiple_choice = False
    loss(batch)["loss_prediction"].backward()
    assert (dynamics.module.core.heads.bias.grad.view(3, 2, OBS).abs().sum((-2, -1)) > 0).all()


def test_each_ensemble_member_trains_as_a_single_model_would(make_batch):
    """Two members copied from one model: each gets the single model's gradient, NLL and bound
    penalty alike (the members' losses summed, as PETS and T-MCL sum them)."""
    torch.manual_seed(0)
    encoder = ContextEncoder(OBS, ACT, H, num_contexts=1)
    single = ContextualDynamics(OBS, ACT, context_size=10, num_heads=3)
    pair = ContextualDynamics(OBS, ACT, context_size=10, num_heads=3, ensemble_size=2)
    members = pair.module.member_parameters()  # name -> [2, ...], views of the trained tensors
    for name, param in single.module.core.named_parameters():
        members[name].data.copy_(param.data.expand(2, *param.shape))
    for model in (single, pair):
        model.module.input_normalizer.load_state_dict(single.module.input_normalizer.state_dict())
        model.module.delta_normalizer.load_state_dict(single.module.delta_normalizer.state_dict())
    batch = make_batch()
    PredictionLoss(single, encoder)(batch)["loss_prediction"].backward()
    PredictionLoss(pair, encoder)(batch)["loss_prediction"].backward()
    members = pair.module.member_parameters()
    for name, param in single.module.core.named_parameters():
        for member in range(2):
            torch.testing.assert_close(members[name].grad[member], param.grad, rtol=1e-4, atol=1e-6)


def test_prediction_loss_uses_the_history_context(make_batch):
    model = build_context_model("cadm", OBS, ACT, num_confounders=2)
    batch = make_batch()
    base = model.loss.prediction_loss(batch)["loss_prediction"]
    batch["history"] = batch["history"] + 1.0
    assert model.loss.prediction_loss(batch)["loss_prediction"] != base
    with pytest.raises(ValueError, match="needs a context_encoder"):
        PredictionLoss(ContextualDynamics(OBS, ACT, context_size=10))


def renamed_domino_loss(history_key: str = "history", mask_key: str = "history_mask") -> DominoLoss:
    """DOMINO's loss with N = 2, its encoders reading ``history_key``/``mask_key``; seeded, so two
    calls build the same weights."""
    torch.manual_seed(0)
    encoder = ContextEncoder(OBS, ACT, H, num_contexts=2, history_key=history_key, mask_key=mask_key)
    trajectory_encoder = TrajectoryEncoder(OBS, ACT, H, segment_key=history_key, mask_key=mask_key)
    dynamics = ContextualDynamics(OBS, ACT, context_size=20, context_mode="input", num_heads=3)
    return DominoLoss(PredictionLoss(dynamics, encoder), DecomposedInfoNCELoss(encoder, trajectory_encoder))


def test_history_keys_are_the_encoders_and_set_keys_renames_the_sub_batches(make_batch):
    batch = make_batch()
    reference = renamed_domino_loss()(batch)
    renamed = make_batch()
    for sub in (renamed, *(renamed[key] for key in CONTRASTIVE)):
        sub.rename_key_("history", "past")
        sub.rename_key_("history_mask", "past_mask")
    renamed.rename_key_("positive", "same_setting")
    renamed.rename_key_("window", "future")
    loss = renamed_domino_loss("past", "past_mask")
    loss.set_keys(
        positive="same_setting",
        observation=("future", "observation"),
        action=("future", "action"),
        next_observation=("future", "next_observation"),
    )
    assert loss.infonce_loss.tensor_keys.positive == "same_setting"
    assert loss.prediction_loss.tensor_keys.action == ("future", "action")
    assert ("same_setting", "past_mask") in loss.in_keys and ("future", "action") in loss.in_keys
    out = loss(renamed)
    for key in ("loss_prediction", "loss_infonce", "infonce_trajectory", "infonce_cross"):
        assert torch.equal(out[key], reference[key]), key
    with pytest.raises(ValueError, match="history is not an accepted tensordict key"):
        loss.set_keys(history="past")  # the encoders' in_keys name it


def test_in_keys_are_all_a_loss_reads(make_batch):
    batch = make_batch()
    loss = renamed_domino_loss()
    history = ["history", "history_mask"]
    contrastive = [(sub, key) for sub in CONTRASTIVE for key in history]
    window = [("window", key) for key in ("observation", "action", "next_observation")]
    assert loss.in_keys == [*history, *window, *contrastive]
    assert torch.equal(loss(batch.select(*loss.in_keys))["loss_infonce"], loss(batch)["loss_infonce"])
    mino = build_context_model("mino", OBS, ACT, num_confounders=2).loss
    assert not any("same_episode" in str(key) for key in mino.in_keys)  # no cross terms with N = 1
    assert build_context_model("none", OBS, ACT, 2).loss.in_keys == window


def test_a_missing_or_misshapen_sub_batch_is_named(make_batch):
    loss = make_infonce(num_contexts=2)
    batch = make_batch()
    del batch["positive"]
    with pytest.raises(KeyError, match=r"has no sub-tensordict 'positive' \(tensor_keys.positive\)"):
        loss(batch)
    batch = make_batch()
    batch["negatives"].batch_size = batch["negatives"].batch_size[:1]  # [B] where [B, K-1] is due
    with pytest.raises(ValueError, match="'history' past each sub-batch's batch size must have one shape"):
        loss(batch)


def test_the_losses_keep_their_stored_values(make_batch):
    """Values of main's losses before the sub-tensordict refactoring (commit 97de876), same seeds."""
    torch.manual_seed(0)
    model = build_context_model("domino", OBS, ACT, 3, hidden_size=32, depth=2)
    out = model.loss(make_batch(batch=8, seed=1))
    assert out["loss_infonce"].item() == pytest.approx(75.12208557128906, rel=1e-5)
    assert out["loss_prediction"].item() == pytest.approx(1.6133806705474854, rel=1e-5)
    assert out["infonce_cross_sum"].item() == pytest.approx(-1.8505502939224243, rel=1e-5)
    stored = torch.tensor([-21.815196990966797, -26.435443878173828, -26.277759552001953])
    torch.testing.assert_close(out["infonce_trajectory"], stored)


# ------------------------------------------------------------------ presets


def test_presets_are_configurations_of_the_same_classes(make_batch):
    table = {
        name: (p.num_contexts, p.context_mode, p.num_heads, p.multiple_choice, p.use_infonce)
        for name, p in PRESETS.items()
    }
    assert table == {
        "domino": (-1, "input", 3, True, True),
        "domino_factored": (-1, "input", 3, True, True),  # per-head positives: tests/test_shared_factors.py
        "mino": (1, "input", 3, True, True),
        "tmcl": (1, "heads", 3, True, False),
        "cadm": (1, "input", 1, False, False),
        "none": (0, "none", 1, False, False),
        "oracle": (1, "input", 3, True, False),
        "ria": (1, "input", 1, False, False),
    }
    batch = make_batch()
    for name in PRESETS:
        if name == "oracle":  # its encoder reads the true confounders: tests/test_encoder_contract.py
            continue
        if name == "domino_factored":  # its batch has per-head positives: tests/test_shared_factors.py
            with pytest.raises(ValueError, match="needs one positive per head"):
                build_context_model(name, OBS, ACT, num_confounders=3).loss(batch)
            continue
        model = build_context_model(name, OBS, ACT, num_confounders=3)
        out = model.loss(batch)
        assert type(model.dynamics) is ContextualDynamics
        assert ("loss_infonce" in out) == PRESETS[name].use_infonce
        assert ("loss_relation" in out) == PRESETS[name].use_relation
        if model.context_encoder is not None:
            assert model.context_encoder.num_contexts == (3 if name == "domino" else 1)
    assert build_context_model("none", OBS, ACT, 3).context_encoder is None
    with pytest.raises(ValueError, match="unknown preset 'pets'"):
        get_preset("pets")
