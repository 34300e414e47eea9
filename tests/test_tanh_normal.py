"""The TanhNormal written out (modules/tanh_normal.py) and the actor that uses it: TorchRL's values."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor, TanhNormal

from torchrl_domino.benchmarking.ppo_throughput import torchrl_actor
from torchrl_domino.modules import make_actor
from torchrl_domino.modules.tanh_normal import (
    TanhBounds,
    tanh_normal_deterministic,
    tanh_normal_draw,
    tanh_normal_log_prob,
)


@pytest.fixture
def params() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    loc = 3 * torch.randn(64, 3, generator=generator)  # some saturate the tanh
    scale = torch.rand(64, 3, generator=generator) + 0.05
    return loc, scale, torch.tensor([-2.0, -1.0, 0.0]), torch.tensor([2.0, 1.0, 0.5])


def test_the_draw_is_torchrls_draw_under_the_same_seed(params):
    loc, scale, low, high = params
    torch.manual_seed(7)
    expected, expected_log_prob = TanhNormal(loc, scale, low=low, high=high).rsample_and_log_prob()
    torch.manual_seed(7)
    action, log_prob = tanh_normal_draw(loc, scale, TanhBounds(low, high))
    assert torch.equal(action, expected)
    torch.testing.assert_close(log_prob, expected_log_prob, rtol=1e-6, atol=1e-5)


def test_the_deterministic_sample_and_the_log_prob_are_torchrls(params):
    loc, scale, low, high = params
    distribution = TanhNormal(loc, scale, low=low, high=high)
    assert torch.equal(
        tanh_normal_deterministic(loc, TanhBounds(low, high)), distribution.deterministic_sample
    )
    action = distribution.sample()
    torch.testing.assert_close(
        tanh_normal_log_prob(action, loc, scale, low, high),
        distribution.log_prob(action),
        rtol=1e-6,
        atol=1e-5,
    )


@pytest.mark.parametrize("explore", [ExplorationType.RANDOM, ExplorationType.DETERMINISTIC, None])
def test_the_actor_writes_what_torchrls_probabilistic_actor_writes(explore):
    spec = Bounded(-2 * torch.ones(2), torch.tensor([2.0, 0.5]), shape=(2,))
    ours = make_actor(obs_dim=3, context_size=0, action_spec=spec)
    torchrl = torchrl_actor(ours)  # TorchRL's own actor over the same network
    assert type(torchrl) is ProbabilisticActor and torchrl.module[0] is ours.module[0]
    observation = TensorDict({"observation": torch.randn(16, 3)}, [16])
    outputs = []
    for actor in (ours, torchrl):
        torch.manual_seed(3)
        if explore is None:  # the actor's default: deterministic
            outputs.append(actor(observation.clone()))
        else:
            with set_exploration_type(explore):
                outputs.append(actor(observation.clone()))
    ours_out, torchrl_out = outputs
    assert (
        set(ours_out.keys())
        == set(torchrl_out.keys())
        == {"observation", "loc", "scale", "action", "action_log_prob"}
    )
    assert torch.equal(ours_out["action"], torchrl_out["action"])
    torch.testing.assert_close(
        ours_out["action_log_prob"], torchrl_out["action_log_prob"], rtol=1e-6, atol=1e-5
    )
    # the gradient reaches the network through the draw, as through TorchRL's rsample
    with set_exploration_type(ExplorationType.RANDOM):
        ours(observation.clone())["action"].sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in ours.parameters())
    # the losses' distribution is TorchRL's own
    assert isinstance(ours.get_dist(ours_out), TanhNormal)
