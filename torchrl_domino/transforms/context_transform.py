"""Writes the context of a frozen encoder into every step, for policies that condition on it."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_domino.modules import ContextEncoder, context_shape


class ContextTransform(Transform):
    """Runs ``encoder`` (g_φ, frozen) on ``history``/``history_mask`` after every reset and step and
    writes ``context`` ``[*B, N, m]`` (Algorithm 2's c_0…c_N for π(a | s, c) and V(s, c)).

    Put it after ``HistoryStack``, on top of a batched env (a vector env's copies, or a
    ``ParallelEnv``'s workers), so the encoder runs once per step for all of them. The collected data
    then carries ``context``, so the PPO loss never re-encodes histories and no gradient can reach the
    encoder.

    TorchRL's ``ModuleTransform`` would be the built-in for this, but in 0.15 it does not run on reset
    outputs, so the first step of every episode would have no context.
    """

    def __init__(self, encoder: ContextEncoder) -> None:  # or any encoder of the contract
        super().__init__(in_keys=list(encoder.in_keys), out_keys=list(encoder.out_keys))
        self.encoder = encoder

    @torch.no_grad()
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.encoder(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        num_contexts = getattr(self.encoder, "num_contexts", None)
        context_dim = getattr(self.encoder, "context_dim", None)
        if num_contexts is None or context_dim is None:  # a history encoder of the contract
            history_len, transition_dim = observation_spec[self.in_keys[0]].shape[-2:]
            num_contexts, context_dim = context_shape(self.encoder, history_len, transition_dim)
        shape = (*observation_spec.shape, num_contexts, context_dim)
        device = observation_spec.device
        observation_spec[self.out_keys[0]] = Unbounded(shape=shape, dtype=torch.float32, device=device)
        return observation_spec
