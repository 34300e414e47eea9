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


def _losses_and_gradients(loss: IterationKLPENPPOLoss, batch: TensorDict, path: str):
    loss.forward_path = path
    loss.zero_grad()
    torch.manual_seed(1)  # the entropy's one draw
    out = loss(batch)
    total = sum(value for key, value in out.items() if key.startswith("loss_"))
    total.backward()
    gradients = [p.grad.clone() for p in loss.parameters()]
    return out, gradients


@pytest.mark.parametrize(("act_dim", "bound", "context"), [(1, 1.0, 0), (2, 2.0, 4), (3, 0.5, 0)])
def test_the_faster_forward_paths_compute_torchrls_loss(act_dim, bound, context):
    """ "written" and "modules" give TorchRL's losses, KL, entropy and gradients, on a moved policy and
    some saturated actions, with bounds of any width, a context and input normalisation."""
    torch.manual_seed(0)
    spec = Bounded(-bound * torch.ones(act_dim), bound * torch.ones(act_dim), shape=(act_dim,))
    actor = make_actor(3, context, spec, normalize_inputs=True)
    critic = make_critic(3, context, normalize_inputs=True)
    loss = IterationKLPENPPOLoss(actor, critic, entropy_coeff=0.01)
    assert loss._fast is not None
    size = 64
    batch = TensorDict({"observation": 3 * torch.randn(size, 3)}, [size])
    if context:
        batch["context"] = torch.randn(size, 2, context // 2)
    with torch.no_grad():
        actor(batch)
        batch["action"][:4] = bound * torch.sign(batch["action"][:4])  # at the bounds: the atanh clamps
        batch["advantage"] = torch.randn(size, 1)
        batch["value_target"] = torch.randn(size, 1)
        for parameter in loss.parameters():  # π_θ ≠ π_old
            parameter.add_(0.3 * torch.randn_like(parameter))
    reference, reference_gradients = _losses_and_gradients(loss, batch, "torchrl")
    for path in ("modules", "written"):
        out, gradients = _losses_and_gradients(loss, batch, path)
        assert set(out.keys()) == set(reference.keys())
        for key in reference.keys():  # noqa: SIM118  (a TensorDict iterates over its rows)
            torch.testing.assert_close(out[key], reference[key], rtol=1e-5, atol=1e-6, msg=f"{path} {key}")
        for got, expected in zip(gradients, reference_gradients, strict=True):
            torch.testing.assert_close(
                got, expected, rtol=1e-4, atol=1e-5
            )  # two actor passes summed in TorchRL
    assert float(reference["kl"].mean()) > 0


def test_the_faster_forward_falls_back_to_torchrls_where_it_would_differ():
    loss = make_loss(clip_value=0.2)  # a value clip the faster path does not compute
    assert loss._fast is None
    loss = make_loss()
    batch = rollout(loss)
    batch["shifted_valid"] = torch.ones(64, dtype=torch.bool)  # a mask TorchRL's reduction reads
    calls = []
    loss.fast_forward = lambda *args: calls.append(args)
    loss(batch)
    assert not calls
    with pytest.raises(ValueError, match="forward_path"):
        loss.forward_path = "fast"
    loss = make_loss()
    loss.load_state_dict(loss.state_dict())  # in place: the modules' tensors stay the loss's own
    assert loss._fast is not None
    spec = Bounded(-torch.ones(1), torch.ones(1), shape=(1,))
    actor, critic = make_actor(3, 0, spec, normalize_inputs=True), make_critic(3, 0, normalize_inputs=True)
    loss = IterationKLPENPPOLoss(actor, critic)
    assert loss._fast is not None
    loss.double()  # the normalisers' float32 buffers: the loss's copies and the modules' part ways
    assert loss._fast is None
