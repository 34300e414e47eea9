"""RIA (Guo et al., ICLR 2022): its relation loss by hand, its gradients, its recipes, a smoke run."""

from __future__ import annotations

import json
import math

import pytest
import torch

from torchrl_domino.objectives import RelationalInterventionLoss, build_context_model
from torchrl_domino.objectives.relational import intervention_distance, relation_targets, relational_bce
from torchrl_domino.training import ContextModelUpdater, load_checkpoint
from torchrl_domino.training.config.checks import compose_config

OBS, ACT = 3, 1  # the sizes of make_batch's batches
MODEL_BASED_METHODS = ("domino", "mino", "tmcl", "cadm", "none", "oracle", "ria")


def ria_model(**kwargs):
    torch.manual_seed(0)
    return build_context_model("ria", OBS, ACT, num_confounders=2, hidden_size=16, depth=2, **kwargs)


# ------------------------------------------------------------------ the loss by hand


def test_the_intervention_distance_by_hand():
    anchor = torch.tensor([[[0.0, 0.0], [1.0, 1.0]]])  # [B=1, M=2, o=2]: μ(s_n, a_n, ẑ_i)
    candidates = torch.stack(
        [anchor[0], torch.tensor([[1.0, -1.0], [1.0, 3.0]])]  # |gaps|: [1, 1] and [0, 2]
    ).unsqueeze(0)  # [B=1, K=2, M=2, o=2]
    assert torch.allclose(intervention_distance(anchor, candidates), torch.tensor([[0.0, 1.0]]))


def test_the_soft_targets_by_hand():
    # d = {0, 1, 0, 3}: mean 1, population variance (1 + 0 + 1 + 4) / 4 = 1.5
    distance = torch.tensor([[0.0, 1.0], [0.0, 3.0]])
    std = math.sqrt(1.5)
    expected = torch.tensor([[1.0, math.exp(-1 / std / 0.5)], [1.0, math.exp(-3 / std / 0.5)]])
    assert torch.allclose(relation_targets(distance, temperature=0.5), expected, atol=1e-6)
    with pytest.raises(ValueError, match="temperature=0"):
        relation_targets(distance, temperature=0.0)


def test_the_weighted_cross_entropy_by_hand():
    # σ(ln 3) = 3/4: −log σ = log(4/3) and −log(1 − σ) = log 4
    logits = torch.full((1, 2), math.log(3.0))
    target = 0.25
    loss = relational_bce(logits, torch.tensor([[1.0, target]]))
    negative = target * math.log(4 / 3) + (1 - target) * math.log(4)
    assert loss.item() == pytest.approx((math.log(4 / 3) + negative) / 2, rel=1e-6)


def test_the_loss_module_is_those_steps_on_its_own_contexts(make_batch):
    model = ria_model()
    relation = model.loss.relation_loss
    with torch.no_grad():  # a head that says σ = 3/4 to every pair
        relation.relational_head.net[0].weight.zero_()
        relation.relational_head.net[0].bias.fill_(math.log(3.0))
    batch = make_batch()
    out = relation(batch)
    anchor, candidates = relation.contexts(batch)
    assert candidates.shape == (8, 8, 1, 10)  # [B, K = 1 + 7 other episodes, N, m]
    targets = relation_targets(relation.distances(batch, anchor, candidates), 0.6)
    per_pair = targets * math.log(4 / 3) + (1 - targets) * math.log(4)  # 1 → log(4/3)
    assert out["loss_relation"].item() == pytest.approx(per_pair.mean().item(), rel=1e-5)
    assert out["relation_positive_probability"].item() == pytest.approx(0.75)
    assert out["relation_negative_target"].item() == pytest.approx(targets[:, 1:].mean().item())


def test_it_reads_no_environment_label(make_batch):
    batch = make_batch().exclude("positive", "negatives")  # the draws made by setting_id
    out = ria_model().loss(batch)
    assert torch.isfinite(out["loss_relation"]) and torch.isfinite(out["loss_prediction"])


def test_distances_average_over_the_first_m_state_action_pairs(make_batch):
    batch = make_batch()
    model = ria_model(intervention_samples=3)
    relation = model.loss.relation_loss
    anchor, candidates = relation.contexts(batch)
    first_three = relation.distances(batch[:3], anchor, candidates)  # same (s, a) rows
    assert torch.allclose(relation.distances(batch, anchor, candidates), first_three)
    with pytest.raises(ValueError, match="intervention_samples=0"):
        ria_model(intervention_samples=0)


# ------------------------------------------------------------------ gradients


def test_gradients_reach_the_encoder_and_the_head_not_the_dynamics(make_batch):
    model = ria_model()
    model.loss.relation_terms(make_batch())["loss_relation"].backward()
    head = model.loss.relation_loss.relational_head
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in head.parameters())
    encoder_grads = [p.grad for p in model.context_encoder.parameters() if p.grad is not None]
    assert encoder_grads and sum(g.abs().sum() for g in encoder_grads) > 0
    assert all(p.grad is None for p in model.dynamics.parameters())  # the weights are stop-gradient


def test_domino_loss_weighs_the_relation_term_and_forwards_its_keys(make_batch):
    batch = make_batch()
    plain = ria_model().loss.relation_terms(batch)["loss_relation"]
    weighted = ria_model(relation_weight=0.5).loss
    assert weighted.relation_terms(batch)["loss_relation"].item() == pytest.approx(0.5 * plain.item())
    assert weighted.reads_episode_pairs
    weighted.set_keys(other_episodes="others")
    assert weighted.relation_loss.tensor_keys.other_episodes == "others"
    assert not build_context_model("cadm", OBS, ACT, 2).loss.reads_episode_pairs


def test_the_updater_steps_the_relation_term_before_the_prediction(make_batch):
    model = ria_model()
    head = model.loss.relation_loss.relational_head
    before = [p.detach().clone() for p in (*head.parameters(), *model.dynamics.parameters())]
    losses = ContextModelUpdater(model, lr=1e-2).step(make_batch())
    assert {"loss_relation", "grad_norm_relation", "loss_prediction", "grad_norm_prediction"} <= losses.keys()
    assert losses["grad_norm_relation"] > 0
    after = [*head.parameters(), *model.dynamics.parameters()]
    assert all(not torch.equal(b, a) for b, a in zip(before[:2], after[:2], strict=True))  # r's W, b
    assert any(not torch.equal(b, a) for b, a in zip(before[2:], after[2:], strict=True))


# ------------------------------------------------------------------ recipes and a run


@pytest.mark.parametrize("method", MODEL_BASED_METHODS)
def test_each_noadapt_recipe_is_its_method_without_adaptive_planning(method):
    adaptive = compose_config([f"recipe=mb_{method}"])
    fixed = compose_config([f"recipe=mb_{method}_noadapt"])
    assert fixed.planner.adaptive is False
    assert fixed.loss.preset == method
    fixed.planner.adaptive = adaptive.planner.adaptive
    assert fixed == adaptive  # nothing else differs


def test_ria_recipe_has_the_official_temperature_and_no_adaptive_planning():
    cfg = compose_config(["recipe=mb_ria"])
    assert (cfg.loss.preset, cfg.loss.relation_temperature, cfg.planner.adaptive) == ("ria", 0.6, False)
    assert isinstance(ria_model().loss.relation_loss, RelationalInterventionLoss)


def test_a_ria_smoke_run_writes_its_results(run_train, smoke, tmp_path):
    run_train("recipe=mb_ria", *smoke, f"hydra.run.dir={tmp_path / 'run'}")
    summary = json.loads((tmp_path / "run" / "results.json").read_text())
    scalars = summary["history"][-1]["scalars"]
    assert summary["iteration"] == 3
    assert math.isfinite(scalars["train/loss_relation"]) and scalars["train/grad_norm_relation"] > 0
    assert math.isfinite(scalars["eval/test/return"])


def test_in_keys_are_all_it_reads(make_batch):
    loss = ria_model().loss
    batch = make_batch()
    assert ("same_episode", "history") in loss.relation_loss.in_keys
    assert not any("positive" in str(key) or "negatives" in str(key) for key in loss.relation_loss.in_keys)
    out = loss.relation_loss(batch.select(*loss.relation_loss.in_keys))
    assert torch.isfinite(out["loss_relation"])


def test_a_resumed_ria_run_gets_its_relational_head_back(run_train, smoke, tmp_path):
    run_dir = tmp_path / "run"
    run_train("recipe=mb_ria", *smoke, "algo.iterations=1", f"hydra.run.dir={run_dir}")
    head = load_checkpoint(run_dir)["modules"]["relational_head"]
    assert head["net.0.weight"].shape == (1, 20)  # [ẑ_i, ẑ_j] with m = 10
