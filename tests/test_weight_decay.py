"""Per-layer weight decay (training/weight_decay.py): the official rule and its equality to an L2 loss."""

import pytest
import torch

from torchrl_domino.modules import ContextualDynamics
from torchrl_domino.training.weight_decay import check_weight_decays, layer_decay_groups, linear_weights

OFFICIAL_DYNAMICS = (2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4)


def test_each_linear_layer_takes_its_coefficient_and_the_last_extends():
    dynamics = ContextualDynamics(3, 2, 4, "input", num_heads=2, hidden_size=8, depth=4)
    groups = layer_decay_groups([dynamics], dynamics, (1e-3, 2e-3))
    decays = [group["weight_decay"] for group in groups]
    assert decays == [1e-3, 2e-3, 2e-3, 2e-3, 2e-3, 0.0]  # 4 trunk layers + heads, then the rest
    assert [tuple(g["params"][0].shape) for g in groups[:2]] == [(8, 9), (8, 8)]
    rest = {id(p) for p in groups[-1]["params"]}
    assert all(id(layer.bias) in rest for layer in dynamics.modules() if isinstance(layer, torch.nn.Linear))
    assert sum(len(g["params"]) for g in groups) == len(list(dynamics.parameters()))


def test_an_ensembles_stacked_weights_are_the_decayed_ones():
    dynamics = ContextualDynamics(3, 2, 4, "input", num_heads=2, hidden_size=8, depth=4, ensemble_size=3)
    weights = linear_weights(dynamics)
    assert [tuple(w.shape) for w in weights] == [(3, 8, 9), (3, 8, 8), (3, 8, 8), (3, 8, 8), (3, 12, 8)]
    trained = {id(p) for p in dynamics.parameters()}
    assert all(id(w) in trained for w in weights)


def test_adam_with_the_groups_steps_as_adam_on_the_loss_plus_the_official_l2():
    torch.manual_seed(0)
    decayed = ContextualDynamics(3, 2, 4, "input", num_heads=2, hidden_size=8, depth=4, ensemble_size=2)
    reference = ContextualDynamics(3, 2, 4, "input", num_heads=2, hidden_size=8, depth=4, ensemble_size=2)
    reference.load_state_dict(decayed.state_dict())
    decays = (0.3, 0.1, 0.2, 0.05, 0.4)  # large, so the decay moves the weights visibly
    obs, act, ctx = torch.randn(16, 3), torch.randn(16, 2), torch.randn(16, 2, 2)

    def task_loss(model):
        mean, log_var = model.module(obs, act, ctx)
        return (mean**2).mean() + log_var.mean()

    with_groups = torch.optim.Adam(layer_decay_groups([decayed], decayed, decays), lr=1e-2)
    plain = torch.optim.Adam(reference.parameters(), lr=1e-2)
    for _ in range(3):
        with_groups.zero_grad()
        task_loss(decayed).backward()
        with_groups.step()
        plain.zero_grad()
        l2 = sum(
            decays[min(i, len(decays) - 1)] * 0.5 * (w**2).sum()
            for i, w in enumerate(linear_weights(reference))
        )  # tf.nn.l2_loss(W) = ½‖W‖², times the layer's coefficient (the official create_dense_layer)
        (task_loss(reference) + l2).backward()
        plain.step()
    for (name, a), b in zip(decayed.state_dict().items(), reference.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, msg=name)
    undecayed = ContextualDynamics(3, 2, 4, "input", num_heads=2, hidden_size=8, depth=4, ensemble_size=2)
    assert not torch.allclose(linear_weights(undecayed)[0], linear_weights(decayed)[0])


def test_no_coefficients_is_one_group_without_decay():
    dynamics = ContextualDynamics(3, 2, 4, "input", num_heads=2, hidden_size=8, depth=2)
    (group,) = layer_decay_groups([dynamics], dynamics, ())
    assert len(group["params"]) == len(list(dynamics.parameters())) and "weight_decay" not in group


@pytest.mark.parametrize("bad", [[-1e-4], ["x"], [True]])
def test_a_bad_coefficient_is_a_one_line_error(bad):
    with pytest.raises(ValueError, match=r"dynamics_weight_decays=.*>= 0"):
        check_weight_decays("dynamics_weight_decays", bad)


def test_the_official_values_pass():
    check_weight_decays("dynamics_weight_decays", list(OFFICIAL_DYNAMICS))
