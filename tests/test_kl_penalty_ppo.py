"""IterationKLPENPPOLoss: TorchRL's KL-penalty PPO with λ adapted once per iteration (Algorithm 2)."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_domino.modules import make_actor, make_critic
from torchrl_domino.objectives import IterationKLPENPPOLoss


def make_loss(**kwargs) -> IterationKLPENPPOLoss:
    torch.manual_seed(0)
    spec = Bounded(-torch.ones(1), torch.ones(1), shape=(1,))
    return IterationKLPENPPOLoss(make_actor(3, 0, spec), make_critic(3, 0), **kwargs)


def rollout(loss: IterationKLPENPPOLoss, size: int = 64) -> TensorDict:
    """A batch the way the collector writes it: observation, the actor's loc/scale/action/log-prob."""
    batch = TensorDict({"observation": torch.randn(size, 3)}, [size])
    with torch.no_grad():
        loss.actor_network(batch)
    batch["advantage"] = torch.randn(size, 1)
    batch["value_target"] = torch.randn(size, 1)
    return batch


def test_forward_leaves_beta_alone_where_torchrl_would_change_it():
    loss = make_loss()
    batch = rollout(loss)
    with torch.no_grad():  # π_θ ≠ π_old: a large KL
        for parameter in loss.actor_network_params.values(True, True):
            parameter.add_(0.5 * torch.randn_like(parameter))
    out = loss(batch)
    assert float(out["kl"].mean()) > 1.5 * loss.dtarg  # TorchRL's forward would double beta here
    assert float(loss.beta) == 1.0


@pytest.mark.parametrize(("kl", "expected"), [(0.1, 2.0), (0.001, 0.5), (0.01, 1.0)])
def test_adapt_beta_follows_algorithm_2(kl, expected):
    assert make_loss().adapt_beta(kl) == expected


def test_beta_stays_in_its_bounds_and_recovers():
    loss = make_loss(beta_min=1e-4, beta_max=1e4)
    for _ in range(500):  # ~150 halvings underflow float32 to exactly 0 without the floor
        loss.adapt_beta(0.0)
    assert float(loss.beta) == pytest.approx(1e-4)
    assert loss.adapt_beta(1.0) == pytest.approx(2e-4)
    for _ in range(500):
        loss.adapt_beta(1.0)
    assert float(loss.beta) == pytest.approx(1e4)


def test_bad_bounds_are_refused():
    with pytest.raises(ValueError, match=r"beta_min=0\.0"):
        make_loss(beta_min=0.0)
