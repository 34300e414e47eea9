"""Context encoder g_φ, trajectory encoder h_w and contextual dynamics f_ϕ."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import EnsembleModule
from torch import nn

from torchrl_domino.modules import (
    ContextEncoder,
    ContextualDynamics,
    Normalizer,
    TrajectoryEncoder,
)

OBS, ACT, H = 3, 1, 10
D = 2 * OBS + ACT


def histories(batch: int = 6, history_len: int = H, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    history = torch.randn(batch, history_len, D, generator=generator)
    mask = torch.rand(batch, history_len, generator=generator) > 0.3
    mask[:, -1] = True
    return history, mask


@pytest.mark.parametrize("num_contexts", [1, 2, 3])
def test_context_encoder_shapes_and_keys(num_contexts):
    encoder = ContextEncoder(OBS, ACT, H, num_contexts=num_contexts, context_dim=10)
    history, mask = histories()
    td = TensorDict({"history": history, "history_mask": mask}, batch_size=[6])
    encoder(td)
    assert td["context"].shape == (6, num_contexts, 10)
    # Any leading dims: [B, K, H, D] -> [B, K, N, m]
    assert encoder.module(history[None].expand(2, -1, -1, -1), mask).shape == (2, 6, num_contexts, 10)


def test_context_encoder_architecture_is_three_hidden_layers_and_single_layer_heads():
    encoder = ContextEncoder(OBS, ACT, H, num_contexts=2, context_dim=10)
    linears = [m for m in encoder.module.body.mlp.modules() if isinstance(m, nn.Linear)]
    assert [lin.out_features for lin in linears] == [256, 128, 64, 2 * 10]


def test_masked_slots_do_not_change_the_context():
    encoder = ContextEncoder(OBS, ACT, H, num_contexts=2)
    history, mask = histories()
    encoder.fit_normalizer(history, mask)
    garbage = history.clone()
    garbage[~mask] = 1e3
    assert torch.allclose(encoder.module(history, mask), encoder.module(garbage, mask))
    # ...while a valid slot does change it.
    changed = history.clone()
    changed[:, -1] += 1.0
    assert not torch.allclose(encoder.module(history, mask), encoder.module(changed, mask))


def test_trajectory_encoder_shapes_and_mask():
    encoder = TrajectoryEncoder(OBS, ACT, segment_len=H, context_dim=10)
    segment, mask = histories()
    out = encoder.module(segment, mask)
    assert out.shape == (6, 10)
    garbage = segment.clone()
    garbage[~mask] = -50.0
    assert torch.allclose(out, encoder.module(garbage, mask))
    many = encoder.module(segment[:, None].expand(-1, 4, -1, -1), mask[:, None].expand(-1, 4, -1))
    assert many.shape == (6, 4, 10)
    assert torch.allclose(many[:, 0], out, atol=1e-6)


def test_normalizer_zero_variance_is_finite_and_saved():
    normalizer = Normalizer(4)
    data = torch.randn(100, 4)
    data[:, 2] = 5.0  # constant feature
    normalizer.fit(data)
    assert normalizer.std[2] == 1.0
    out = normalizer(torch.full((3, 4), 5.0))
    assert torch.isfinite(out).all()
    assert torch.allclose(normalizer.inverse(normalizer(data)), data, atol=1e-5)
    restored = Normalizer(4)
    restored.load_state_dict(normalizer.state_dict())
    assert torch.equal(restored.mean, normalizer.mean) and torch.equal(restored.std, normalizer.std)
    with pytest.raises(ValueError, match="size 4"):
        normalizer.fit(torch.randn(10, 3))


def make_inputs(batch: int = 5, num_contexts: int = 2, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    return (
        torch.randn(batch, OBS, generator=generator),
        torch.randn(batch, ACT, generator=generator),
        torch.randn(batch, num_contexts, 10, generator=generator),
    )


def test_dynamics_trunk_is_four_swish_layers_of_200():
    dynamics = ContextualDynamics(OBS, ACT, context_size=20, context_mode="input", num_heads=3)
    trunk = dynamics.module.core.trunk
    linears = [m for m in trunk.modules() if isinstance(m, nn.Linear)]
    assert [lin.out_features for lin in linears] == [200, 200, 200, 200]
    assert sum(isinstance(m, nn.SiLU) for m in trunk.modules()) == 4


@pytest.mark.parametrize("mode", ["input", "heads", "none"])
@pytest.mark.parametrize("ensemble_size", [1, 3])
def test_dynamics_shapes_context_and_log_var_bounds(mode, ensemble_size):
    dynamics = ContextualDynamics(
        OBS, ACT, context_size=20, context_mode=mode, num_heads=3, ensemble_size=ensemble_size
    )
    obs, act, context = make_inputs()
    td = TensorDict({"observation": obs, "action": act, "context": context}, batch_size=[5])
    dynamics(td)
    assert td["delta_mean"].shape == (5, ensemble_size, 3, OBS)
    log_var = td["delta_log_var"]
    core = dynamics.module.core
    max_log_var = core.max_log_var if ensemble_size == 1 else core.params_td["module", "max_log_var"]
    assert (log_var <= max_log_var.max() + 1e-5).all()
    other = dynamics.module(obs, act, context + 1.0)[0]
    if mode == "none":
        assert torch.equal(other, td["delta_mean"])
        assert "context" not in dynamics.in_keys
    else:
        assert not torch.allclose(other, td["delta_mean"])
    next_mean, next_var = dynamics.predict(obs, act, context)
    assert next_mean.shape == next_var.shape == (5, ensemble_size, 3, OBS)
    assert (next_var > 0).all()


def test_ensemble_uses_tensordict_ensemble_and_members_differ():
    dynamics = ContextualDynamics(OBS, ACT, context_size=20, ensemble_size=4)
    assert isinstance(dynamics.module.core, EnsembleModule)
    obs, act, context = make_inputs()
    mean = dynamics.module(obs, act, context)[0]
    assert not torch.allclose(mean[:, 0], mean[:, 1])


def test_dynamics_normalizers_fit_are_saved_and_zero_variance_is_safe():
    dynamics = ContextualDynamics(OBS, ACT, context_size=20)
    obs = torch.randn(200, OBS)
    act = torch.zeros(200, ACT)  # an action that never varies: zero variance
    nxt = obs + 0.1 * torch.randn(200, OBS)
    dynamics.fit_normalizers(obs, act, nxt)
    mean = dynamics.module(obs, act, torch.randn(200, 2, 10))[0]
    assert torch.isfinite(mean).all()
    state = dynamics.state_dict()
    assert any(key.endswith("input_normalizer.std") for key in state)
    restored = ContextualDynamics(OBS, ACT, context_size=20)
    restored.load_state_dict(state)
    target = restored.normalized_delta(obs, nxt)
    assert torch.allclose(target, dynamics.normalized_delta(obs, nxt))
    assert abs(float(target.mean())) < 0.2


def test_bad_configuration_errors():
    with pytest.raises(ValueError, match="context_mode='middle'"):
        ContextualDynamics(OBS, ACT, context_size=20, context_mode="middle")
    with pytest.raises(ValueError, match="context_size >= 1"):
        ContextualDynamics(OBS, ACT, context_size=0, context_mode="input")
    with pytest.raises(ValueError, match="num_contexts=0"):
        ContextEncoder(OBS, ACT, H, num_contexts=0)
    dynamics = ContextualDynamics(OBS, ACT, context_size=20)
    obs, act, _ = make_inputs()
    with pytest.raises(ValueError, match="needs a context"):
        dynamics.module(obs, act, None)


@pytest.mark.parametrize("mode", ["input", "heads", "none"])
def test_folded_dynamics_equals_the_model(mode):
    from torchrl_domino.planners.folded_dynamics import FoldedDynamics

    torch.manual_seed(0)
    dynamics = ContextualDynamics(OBS, ACT, context_size=20 if mode != "none" else 0, context_mode=mode)
    dynamics.fit_normalizers(torch.randn(300, OBS) * 3 + 1, torch.rand(300, ACT), torch.randn(300, OBS))
    batch, steps = 4, 6
    context = torch.randn(batch, 2, 10) if mode != "none" else None
    heads = torch.tensor([0, 2, 1, 1])
    state, action = torch.randn(batch, steps, OBS), torch.rand(batch, steps, ACT)
    reference, _ = dynamics.predict_delta(state, action, None if context is None else context[:, None])
    reference = reference[:, :, 0]  # [B, S, K, o]
    chosen = reference[torch.arange(batch)[:, None], torch.arange(steps)[None], heads[:, None]]
    assert torch.allclose(FoldedDynamics(dynamics, context, heads, batch)(state, action), chosen, atol=1e-5)
    mean_of_heads = FoldedDynamics(dynamics, context, None, batch)(state, action)
    assert torch.allclose(mean_of_heads, reference.mean(-2), atol=1e-5)
    bf16 = FoldedDynamics(dynamics, context, heads, batch, torch.bfloat16)(state, action)
    assert torch.allclose(bf16, chosen, atol=0.1)
