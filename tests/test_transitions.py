"""The slot layout ``(s, a, s' − s)`` of torchrl_domino.transitions: torch, numpy and the mask rule."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import torchrl_domino.modules
from torchrl_domino.transitions import (
    history_slots,
    split_transitions,
    transition_dim,
    transition_parts,
    transitions,
    transitions_into,
)


def some_steps(batch=(5,), obs_dim=3, act_dim=2):
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(*batch, obs_dim, dtype=torch.float64, generator=gen)
    action = torch.randn(*batch, act_dim, generator=gen)  # float32: cast to the state's dtype
    next_obs = obs + torch.randn(*batch, obs_dim, dtype=torch.float64, generator=gen)
    return obs, action, next_obs


def test_a_slot_is_state_action_and_change():
    obs, action, next_obs = some_steps()
    slot = transitions(obs, action, next_obs)
    assert slot.shape == (5, transition_dim(3, 2)) == (5, 8) and slot.dtype == torch.float64
    assert torch.equal(slot, torch.cat([obs, action.double(), next_obs - obs], -1))
    assert torch.equal(torch.cat(transition_parts(obs, action, next_obs), -1), slot)


def test_the_numpy_twin_is_bit_identical():
    obs, action, next_obs = some_steps(batch=(4, 6))
    out = np.empty((4, 6, 8), dtype=np.float64)
    written = transitions_into(out, obs.numpy(), action.numpy(), next_obs.numpy())
    assert written is out
    assert torch.equal(torch.from_numpy(out), transitions(obs, action, next_obs))


@pytest.mark.parametrize("given", [{"obs_dim": 3}, {"act_dim": 2}])
def test_split_gives_back_the_parts(given):
    obs, action, next_obs = some_steps(batch=(2, 7))
    s, a, delta = split_transitions(transitions(obs, action, next_obs), **given)
    assert torch.equal(s, obs) and torch.equal(a, action.double()) and torch.equal(delta, next_obs - obs)


@pytest.mark.parametrize(
    "given", [{}, {"obs_dim": 3, "act_dim": 2}, {"act_dim": 3}, {"obs_dim": 5}, {"act_dim": 9}]
)
def test_split_refuses_an_impossible_layout(given):
    with pytest.raises(ValueError, match=r"obs_dim|act_dim"):
        split_transitions(torch.zeros(4, 8), **given)


def test_the_mask_counts_min_t_h_valid_slots():
    ends = torch.arange(15)
    times, mask = history_slots(ends, history_len=10)
    assert times.shape == mask.shape == (15, 10)
    assert torch.equal(times[12], torch.arange(2, 12))  # slot j of step e holds transition e − H + j
    assert mask.sum(-1).tolist() == [min(t, 10) for t in range(15)]
    # An episode that starts at step 5: its step 7 has the two transitions 5 and 6.
    _, later = history_slots(torch.tensor([7]), 10, torch.tensor([5]))
    assert later[0].nonzero().squeeze(-1).tolist() == [8, 9]


def test_the_encoders_width_is_the_same_function():
    assert torchrl_domino.modules.transition_dim is transition_dim
