"""The cross estimators as objects: one per ``loss.cross_estimator`` name, built in one place
(``make_cross_estimator``), a user's own accepted by the loss, a bad name a one-line error, and the state
dict of CLUB's critic loadable under the keys it had before the estimators were objects."""

from __future__ import annotations

import pytest
import torch

from torchrl_domino.modules import ContextEncoder, TrajectoryEncoder
from torchrl_domino.objectives import (
    CrossEstimator,
    CrossTerms,
    DecomposedInfoNCELoss,
    build_context_model,
    make_cross_estimator,
)
from torchrl_domino.objectives.cross_estimators import CROSS_ESTIMATORS

OBS, ACT, H = 3, 1, 10  # conftest's make_batch
NAMES = ("paper", "floor", "club", "hsic", "nhsic", "dcor", "cca", "none")


def make_loss(cross_estimator, num_contexts: int = 2, **kwargs) -> DecomposedInfoNCELoss:
    torch.manual_seed(0)
    return DecomposedInfoNCELoss(
        ContextEncoder(OBS, ACT, H, num_contexts=num_contexts, context_dim=4, hidden_sizes=(16,)),
        TrajectoryEncoder(OBS, ACT, H, context_dim=4, hidden_sizes=(16,)),
        cross_estimator=cross_estimator,
        **kwargs,
    )


def test_the_names_are_the_configs_and_each_builds_its_estimator(make_batch):
    assert CROSS_ESTIMATORS == NAMES
    batch = make_batch()
    for name in NAMES:
        estimator = make_cross_estimator(name, num_contexts=2, context_dim=4)
        assert isinstance(estimator, CrossEstimator) and estimator.name == name
        assert estimator.reads_cross_histories == (name in ("paper", "floor"))
        assert (estimator.critic is not None) == (name == "club")
        loss = make_loss(name)
        assert loss.cross_estimator.name == name and loss.cross_critic is loss.cross_estimator.critic
        out = loss(batch)
        assert torch.isfinite(out["loss_infonce"]) and out["infonce_cross"].shape == (2, 2)
        assert ("loss_cross_critic" in out) == (name == "club")


def test_a_bad_name_is_a_one_line_error_listing_the_names():
    allowed = "choose one of paper, floor, club, hsic, nhsic, dcor, cca, none"
    for build in (lambda: make_cross_estimator("clubs"), lambda: make_loss("clubs")):
        with pytest.raises(ValueError) as error:
            build()
        assert str(error.value) == f"cross_estimator='clubs' is not allowed; {allowed}"
    with pytest.raises(TypeError, match=r"cross_estimator must be a name .* or a CrossEstimator, got int"):
        make_loss(3)


class ScaledCosine(CrossEstimator):
    """A user's estimator: the squared cosine of each pair of heads, times a learned scale (its critic),
    with a loss of its own."""

    name = "scaled_cosine"

    def __init__(self) -> None:
        super().__init__()
        self.critic = torch.nn.Linear(1, 1, bias=False)

    def forward(self, context, infonce=None):
        unit = torch.nn.functional.normalize(context, dim=-1)
        cosine = (unit @ unit.transpose(-2, -1)) ** 2
        estimate = cosine * ~torch.eye(context.shape[1], dtype=torch.bool)
        scale = self.critic.weight.squeeze()
        return CrossTerms(
            estimate, scale * estimate, {"loss_scale": (scale - 1) ** 2 * context.new_ones(len(context))}
        )


class ReadsEq8(CrossEstimator):
    """A user's estimator of Eq. 8's InfoNCE estimates: half of each."""

    name = "half_paper"
    reads_cross_histories = True

    def forward(self, context, infonce=None):
        return CrossTerms(infonce, infonce / 2)


def test_the_loss_calls_a_users_estimator_through_the_interface(make_batch):
    batch = make_batch()
    loss = make_loss(ScaledCosine(), cross_weight=0.5)
    out = loss(batch)
    context = loss.context_encoder.module(batch["history"], batch["history_mask"])
    terms = loss.cross_estimator(context)
    trajectory = loss.context_trajectory_terms(context, batch)
    expected = (-trajectory.sum(-1) + 0.5 * terms.minimised.sum((-2, -1))).mean()
    assert torch.allclose(out["loss_infonce"], expected, atol=1e-6)
    assert torch.allclose(out["infonce_cross"], terms.estimate.mean(0))
    assert set(out.keys()) >= {"loss_scale"} and loss.cross_critic is loss.cross_estimator.critic
    assert loss.cross_critic.weight in set(loss.parameters())  # a submodule: trained and checkpointed
    assert "cross_estimator.critic.weight" in loss.state_dict()

    paper, half = make_loss("paper"), make_loss(ReadsEq8())
    assert set(half.in_keys) == set(paper.in_keys)  # it reads c_j⁺ and c_j⁻ as paper does
    cross = paper.cross_context_terms(context, batch)
    expected = (-trajectory.sum(-1) + cross.sum((-2, -1)) / 2).mean()
    assert torch.allclose(half(batch)["loss_infonce"], expected, atol=1e-5)
    assert build_context_model("domino", OBS, ACT, 2, cross_estimator=ReadsEq8()).loss.infonce_loss


# The keys of a club loss before the estimators were objects (computed from that code), beside the encoders'.
LEGACY_CLUB_KEYS = [f"cross_critic.net.{layer}.{kind}" for layer in (0, 2, 4) for kind in ("weight", "bias")]


def test_the_state_dict_keys_and_the_legacy_ones_load():
    for name in NAMES:
        loss = make_loss(name)
        encoders = [key for key in loss.state_dict() if key.split(".")[0].endswith("_encoder")]
        others = [key for key in loss.state_dict() if key not in encoders]
        expected = [k.replace("cross_critic.", "cross_estimator.critic.") for k in LEGACY_CLUB_KEYS]
        assert others == (expected if name == "club" else [])
    source, target = make_loss("club"), make_loss("club")
    torch.nn.init.constant_(target.cross_critic.net[0].weight, 0.0)
    legacy = {
        k.replace("cross_estimator.critic.", "cross_critic."): v for k, v in source.state_dict().items()
    }
    assert [k for k in legacy if k.startswith("cross_critic.")] == LEGACY_CLUB_KEYS
    target.load_state_dict(legacy)  # strict
    assert torch.equal(target.cross_critic.net[0].weight, source.cross_critic.net[0].weight)

    # nested: DominoLoss's infonce_loss.cross_critic.*
    models = [build_context_model("domino", OBS, ACT, 2, cross_estimator="club", depth=2) for _ in range(2)]
    state = {
        k.replace("infonce_loss.cross_estimator.critic.", "infonce_loss.cross_critic."): v
        for k, v in models[0].loss.state_dict().items()
    }
    assert any(k.startswith("infonce_loss.cross_critic.net.") for k in state)
    models[1].loss.load_state_dict(state)
    for a, b in zip(models[0].loss.parameters(), models[1].loss.parameters(), strict=True):
        assert torch.equal(a, b)
