"""positives=shared_factor: per-head positives that share exactly the anchor's value of one confounder,
negatives that differ in it, the loss's per-head terms, the presets, and the one-line refusals."""

from __future__ import annotations

import itertools
import math

import pytest
import torch
from synthetic_steps import K1, F, H, make_sampler, make_traj
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_domino import keys
from torchrl_domino.data import positive_other_episode
from torchrl_domino.data.shared_factors import check_shared_factor_space
from torchrl_domino.modules import ContextEncoder, TrajectoryEncoder
from torchrl_domino.objectives import DecomposedInfoNCELoss, build_context_model
from torchrl_domino.training.config.checks import ConfigError, check_overrides

# A 3 × 2 grid of settings (u_0 in {0, 1, 2}, u_1 in {5, 7}), two trajectories each.
GRID = list(itertools.product((0.0, 1.0, 2.0), (5.0, 7.0)))


def grid_buffer(grid=GRID, per_setting: int = 2):
    parts, traj = [], 10
    for setting, values in enumerate(grid):
        for _ in range(per_setting):
            part = make_traj(traj, 20, setting)
            part[keys.CONFOUNDERS] = torch.tensor(values).expand(20, 2).clone()
            parts.append(part)
            traj += 1
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    buffer.extend(torch.cat(parts))
    return buffer


def test_each_heads_positive_shares_only_its_confounder_and_its_negatives_differ_in_it():
    batch = make_sampler(grid_buffer(), positives="shared_factor", batch_size=256).sample()
    anchor = batch[keys.CONFOUNDERS]  # [B, n]
    assert batch[keys.POSITIVE].batch_size == (256, 2)
    assert batch[keys.NEGATIVES].batch_size == (256, 2, K1)
    segment = batch[keys.POSITIVE, keys.CONFOUNDERS]  # [B, head, n]
    assert batch[keys.POSITIVE, keys.SHARES_FACTOR].all()  # the grid always has such a setting
    for head in range(2):
        other = 1 - head
        assert torch.equal(segment[:, head, head], anchor[:, head])  # shares u_head
        assert (segment[:, head, other] != anchor[:, other]).all()  # and differs in the other
    # the segments come from the trajectories they name: setting ids agree with the values
    ids = batch[keys.POSITIVE, keys.SETTING_ID]
    values = torch.tensor(GRID)[ids]
    assert torch.equal(values, segment)
    negative_values = torch.tensor(GRID)[batch[keys.NEGATIVES, keys.SETTING_ID]]  # [B, head, K-1, n]
    for head in range(2):
        assert (negative_values[:, head, :, head] != anchor[:, head, None]).all()
    assert batch[keys.POSITIVE, keys.HISTORY].shape == (256, 2, H, 5)
    assert 0.0 <= positive_other_episode(batch) <= 1.0  # per-head positives against [B] anchors


def test_a_buffer_without_a_sharing_setting_falls_back_to_the_anchors_setting_for_that_head():
    grid = [(0.0, 5.0), (1.0, 7.0)]  # no pair shares a value yet (an early iteration)
    batch = make_sampler(grid_buffer(grid), positives="shared_factor", batch_size=64).sample()
    assert not batch[keys.POSITIVE, keys.SHARES_FACTOR].any()
    same_setting = batch[keys.POSITIVE, keys.SETTING_ID] == batch[keys.SETTING_ID].unsqueeze(-1)
    assert same_setting.all()


def test_the_draws_are_repeatable_for_one_seed():
    first = make_sampler(grid_buffer(), positives="shared_factor", seed=3).sample()
    second = make_sampler(grid_buffer(), positives="shared_factor", seed=3).sample()
    assert torch.equal(first[keys.POSITIVE, keys.HISTORY], second[keys.POSITIVE, keys.HISTORY])
    assert torch.equal(first[keys.NEGATIVES, keys.HISTORY], second[keys.NEGATIVES, keys.HISTORY])


@pytest.mark.parametrize("negatives", ["sampled", "in_batch"])
def test_the_loss_scores_each_head_against_its_own_positive(negatives):
    sampled = negatives == "sampled"
    sampler = make_sampler(
        grid_buffer(), positives="shared_factor", batch_size=32, draw_negatives=sampled
    )  # fmt: skip
    batch = sampler.sample().apply(lambda x: x.float() if x.is_floating_point() else x)
    encoder = ContextEncoder(2, 1, history_len=H, num_contexts=2, context_dim=4)
    loss = DecomposedInfoNCELoss(
        encoder, TrajectoryEncoder(2, 1, H, 4), negatives=negatives, positives="shared_factor"
    )
    out = loss(batch)
    assert out["infonce_trajectory"].shape == (2,) and torch.isfinite(out["loss_infonce"])
    if sampled:
        assert float(out["log_k"]) == pytest.approx(math.log(K1 + 1))  # per head, K - 1 negatives
    if not sampled:  # head i's negatives: the other anchors' head-i positives whose u_i differs
        is_negative = loss.in_batch_negatives(batch)
        anchor = batch[keys.CONFOUNDERS]
        own = batch[keys.POSITIVE, keys.CONFOUNDERS].diagonal(dim1=-2, dim2=-1)
        for head in range(2):
            expected = anchor[:, head, None] != own[None, :, head]
            expected.fill_diagonal_(False)
            assert torch.equal(is_negative[head], expected)
        assert "confounders" in loss.in_keys and ("positive", "confounders") in loss.in_keys
    out["loss_infonce"].backward()


def test_the_preset_and_the_refusals():
    model = build_context_model("domino_factored", obs_dim=3, act_dim=1, num_confounders=2)
    assert model.loss.sampler_options == {
        "contrastive": True,
        "draw_negatives": True,
        "positives": "shared_factor",
    }
    assert build_context_model("domino", 3, 1, 2).loss.sampler_options["positives"] == "setting"
    with pytest.raises(ValueError, match="preset 'mino' has 1 context vector"):
        build_context_model("mino", 3, 1, 2, positives="shared_factor")
    with pytest.raises(ValueError, match=r"needs two train values of every confounder; \['length'\] has one"):
        check_shared_factor_space({"mass": (0.5, 1.0), "length": (1.0,)})
    with pytest.raises(ValueError, match="needs two confounders"):
        check_shared_factor_space({"mass": (0.5, 1.0)})
    check_shared_factor_space({"mass": (0.5, 1.0), "length": (1.0, 2.0)})
    with pytest.raises(ValueError, match="positives='shared_factor' needs confounders_key"):
        make_sampler(grid_buffer(), positives="shared_factor", confounders_key=None)
    with pytest.raises(ValueError, match="positives='sometimes' is not allowed"):
        make_sampler(grid_buffer(), positives="sometimes")


def test_a_bad_positives_value_is_one_line_before_the_run():
    with pytest.raises(ConfigError, match="positives='maybe' is not allowed; choose one of setting, shared"):
        check_overrides(["budget=smoke", "loss.positives=maybe"])
    cfg = check_overrides(["recipe=mb_domino_factored", "budget=smoke"])
    assert cfg.loss.preset == "domino_factored"
    check_overrides(["recipe=ppo_domino_factored", "budget=smoke"])


def test_the_future_window_is_untouched_by_the_factored_draws():
    batch = make_sampler(grid_buffer(), positives="shared_factor").sample()
    assert batch[keys.WINDOW].batch_size == (64, F)
