"""In-batch negatives (``negatives="in_batch"``): the functional core against a hand-written
batch-contrastive InfoNCE, the loss against the sampled form on a batch built so that both see the same
negatives, and the sampler that draws only what the in-batch form reads."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F  # noqa: N812  (the conventional alias)
from tensordict import TensorDict

from torchrl_domino import keys
from torchrl_domino.data import ContextBatchSampler
from torchrl_domino.modules import ContextEncoder, TrajectoryEncoder
from torchrl_domino.objectives import DecomposedInfoNCELoss, build_context_model
from torchrl_domino.objectives.functional import in_batch_info_nce, info_nce
from torchrl_domino.training import ContextModelUpdater

OBS, ACT, H = 3, 1, 10


def by_hand(query, positive, pool, is_negative, temperature):
    """Row by row, in float64: log(e^{ψ⁺} / ((1/K_b) Σ_{candidates} e^ψ)), the candidates being the
    positive and the pool's rows marked as negatives (never the row itself)."""
    query, positive, pool = query.detach(), positive.detach(), pool.detach()
    out = []
    for b in range(query.shape[0]):
        q = F.normalize(query[b].double(), dim=-1)
        psi_pos = float(q @ F.normalize(positive[b].double(), dim=-1)) / temperature
        psis = [psi_pos] + [
            float(q @ F.normalize(pool[c].double(), dim=-1)) / temperature
            for c in range(pool.shape[0])
            if c != b and bool(is_negative[b, c])
        ]
        out.append(psi_pos - math.log(sum(math.exp(p) for p in psis) / len(psis)))
    return torch.tensor(out, dtype=torch.float64)


@pytest.mark.parametrize("temperature", [0.1, 1.0])
def test_in_batch_info_nce_equals_a_hand_written_batch_contrastive_infonce_with_masking(temperature):
    g = torch.Generator().manual_seed(0)
    batch = 6
    query, positive = torch.randn(batch, 4, generator=g), torch.randn(batch, 4, generator=g)
    setting = torch.tensor([0, 1, 0, 2, 1, 3])  # rows 0/2 and 1/4 share a setting: not each other's negative
    is_negative = setting.unsqueeze(1) != setting.unsqueeze(0)
    got = in_batch_info_nce(query, positive, positive, is_negative, temperature)
    expected = by_hand(query, positive, positive, is_negative, temperature)
    assert torch.allclose(got.double(), expected, atol=1e-5)
    # rows 0 and 2 have 4 negatives (rows 1, 3, 4, 5), row 5 has 5: each row's ceiling is log K_b
    ceilings = (1 + is_negative.sum(-1)).log()
    assert (got <= ceilings + 1e-5).all()
    # a mask that also drops the diagonal by mistake changes nothing: the diagonal is never a negative
    everything = torch.ones(batch, batch, dtype=torch.bool)
    assert torch.allclose(
        in_batch_info_nce(query, positive, positive, everything, temperature).double(),
        by_hand(query, positive, positive, everything, temperature),
        atol=1e-5,
    )
    with pytest.raises(ValueError, match=r"is_negative must be \[\*, B, B\] = \[\*, 6, 6\], got \(5, 5\)"):
        in_batch_info_nce(query, positive, positive, everything[:5, :5], temperature)


def test_in_batch_info_nce_equals_info_nce_with_the_other_rows_as_negatives():
    g = torch.Generator().manual_seed(1)
    query, positive = torch.randn(2, 5, 4, generator=g), torch.randn(5, 4, generator=g)  # [*, B, m]
    everything = torch.ones(5, 5, dtype=torch.bool)
    got = in_batch_info_nce(query, positive, positive, everything, 0.004)  # [2, 5]
    others = torch.stack([positive[[c for c in range(5) if c != b]] for b in range(5)])  # [B, B-1, m]
    for head in range(2):
        expected = info_nce(query[head], positive, others, 0.004)
        assert torch.allclose(got[head], expected, atol=1e-4)


# ------------------------------------------------------------------ the loss, both forms


def history_td(histories: torch.Tensor, settings: torch.Tensor, trajs: torch.Tensor) -> TensorDict:
    """A sub-batch of full histories ``[*S, H, D]`` with its setting and trajectory ids ``[*S]``."""
    shape = histories.shape[:-2]
    return TensorDict(
        {
            keys.HISTORY: histories,
            keys.HISTORY_MASK: torch.ones(*shape, H, dtype=torch.bool),
            keys.SETTING_ID: settings,
            keys.TRAJ_IDS: trajs,
        },
        batch_size=shape,
    )


def shared_negatives_batch(batch: int, seed: int = 0) -> TensorDict:
    """``batch`` anchors of distinct settings and episodes whose sampled negatives are exactly the other
    anchors' positives (Eq. 7) and whose other-episode histories are exactly the other anchors' histories
    (Eq. 8), so that the sampled and the in-batch forms see the same candidates."""
    g = torch.Generator().manual_seed(seed)
    dim = 2 * OBS + ACT
    anchor, positive, same = (torch.randn(batch, H, dim, generator=g) for _ in range(3))
    ids = torch.arange(batch)
    others = torch.stack([torch.cat([ids[:b], ids[b + 1 :]]) for b in range(batch)])  # [B, B-1]
    td = history_td(anchor, ids, ids)
    td[keys.POSITIVE] = history_td(positive, ids, ids + batch)  # another episode of the same setting
    td[keys.NEGATIVES] = history_td(positive[others], others, others + batch)
    td[keys.SAME_EPISODE] = history_td(same, ids, ids)
    td[keys.OTHER_EPISODES] = history_td(anchor[others], others, others)
    return td


def make_loss(negatives: str, cross_estimator: str) -> DecomposedInfoNCELoss:
    torch.manual_seed(0)
    return DecomposedInfoNCELoss(
        ContextEncoder(OBS, ACT, H, num_contexts=2, architecture="set"),
        TrajectoryEncoder(OBS, ACT, architecture="set"),
        cross_estimator=cross_estimator,
        negatives=negatives,
    )


@pytest.mark.parametrize("cross_estimator", ["paper", "floor", "none"])
def test_the_sampled_and_in_batch_forms_agree_when_they_see_the_same_negatives(cross_estimator):
    batch = shared_negatives_batch(6)
    sampled, in_batch = make_loss("sampled", cross_estimator), make_loss("in_batch", cross_estimator)
    a, b = sampled(batch), in_batch(batch)
    for name in ("loss_infonce", "infonce_trajectory", "infonce_cross", "log_k"):
        assert torch.allclose(a[name], b[name], atol=1e-4), name
    assert b["log_k"].item() == pytest.approx(math.log(6))
    # the in-batch form reads neither of the sampled sub-batches
    assert in_batch(batch.exclude(keys.NEGATIVES, keys.OTHER_EPISODES))["loss_infonce"] == b["loss_infonce"]
    read = set(in_batch.in_keys)
    assert not any(isinstance(k, tuple) and k[0] in (keys.NEGATIVES, keys.OTHER_EPISODES) for k in read)
    assert {keys.SETTING_ID, (keys.POSITIVE, keys.SETTING_ID)} <= read
    assert (keys.TRAJ_IDS in read) == (cross_estimator != "none")  # Eq. 8's episode mask


def test_in_batch_masks_the_negatives_that_share_the_anchors_setting_or_episode():
    batch = shared_negatives_batch(6)
    loss = make_loss("in_batch", "paper")
    context = loss.context_encoder.module(batch[keys.HISTORY], batch[keys.HISTORY_MASK])
    positive = loss.trajectory_encoder.module(
        batch[keys.POSITIVE, keys.HISTORY], batch[keys.POSITIVE, keys.HISTORY_MASK]
    )
    # anchors 0 and 1 now share a setting: neither is the other's negative in Eq. 7
    batch[keys.SETTING_ID] = torch.tensor([0, 0, 2, 3, 4, 5])
    batch[keys.POSITIVE, keys.SETTING_ID] = torch.tensor([0, 0, 2, 3, 4, 5])
    is_negative = batch[keys.SETTING_ID].unsqueeze(1) != batch[keys.SETTING_ID].unsqueeze(0)
    out = loss(batch)
    for head in range(2):
        expected = by_hand(context[:, head], positive, positive, is_negative, loss.trajectory_temperature)
        assert torch.allclose(out["infonce_trajectory"][head].double(), expected.mean(), atol=1e-4)
    assert out["log_k"].item() == pytest.approx((2 * math.log(5) + 4 * math.log(6)) / 6)


def test_a_bad_negatives_name_is_refused_in_one_line():
    with pytest.raises(
        ValueError, match="negatives='inbatch' is not allowed; choose one of sampled, in_batch"
    ):
        make_loss("inbatch", "floor")


# ------------------------------------------------------------------ the sampler and a step


def test_the_sampler_draws_no_negatives_for_the_in_batch_form_and_a_step_trains_on_them(small_buffer):
    model = build_context_model("domino", OBS, ACT, 2, negatives="in_batch")
    assert not model.loss.reads_sampled_negatives
    assert build_context_model("ria", OBS, ACT, 2, negatives="in_batch").loss.reads_sampled_negatives
    sampler = ContextBatchSampler(
        small_buffer(), batch_size=16, generator=torch.Generator().manual_seed(0), draw_negatives=False
    )
    batch = sampler.sample()
    assert keys.NEGATIVES not in batch and keys.OTHER_EPISODES not in batch
    assert batch[keys.POSITIVE, keys.HISTORY].shape == (16, H, 2 * OBS + ACT)
    assert torch.equal(batch[keys.POSITIVE, keys.SETTING_ID], batch[keys.SETTING_ID])
    assert set(model.loss.in_keys) <= set(batch.keys(True, True))
    again = ContextBatchSampler(
        small_buffer(), batch_size=16, generator=torch.Generator().manual_seed(0), draw_negatives=False
    ).sample()
    assert (batch == again).all()  # one seed, one batch
    before = [p.detach().clone() for p in model.context_encoder.parameters()]
    losses = ContextModelUpdater(model, 1e-3).step(batch)
    assert math.isfinite(losses["loss_infonce"]) and math.isfinite(losses["loss_prediction"])
    assert any(not torch.equal(a, p) for a, p in zip(before, model.context_encoder.parameters(), strict=True))
