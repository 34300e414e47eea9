"""A planning-time view of ContextualDynamics with everything constant over a rollout folded in.

During one CEM call the context, the chosen head and the normalisers do not change, so they can be
folded into the weights once: the input normaliser into the first layer, the context into a per-env
bias of the first layer (context at the input) or of the heads (context at the heads), the output
normaliser and the head choice into one ``[o, hidden]`` head per env. What remains per horizon step is
one small matmul, the trunk's matmuls with their Swish, and one batched matmul for the heads — no
concatenation, no log-variance, no normalisation — optionally in bfloat16.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812  (the conventional alias)
from torch import Tensor, nn

from torchrl_domino.modules.dynamics import ContextualDynamics


def _linears(mlp: nn.Module) -> list[nn.Linear]:
    return [layer for layer in mlp.modules() if isinstance(layer, nn.Linear)]


class FoldedDynamics:
    """Mean state change ``[B, S, o]`` of a single-member ``ContextualDynamics`` for ``B`` envs.

    Args:
        dynamics: the model (``ensemble_size == 1``).
        context: ``[B, N, m]`` or ``None`` (``context_mode="none"``).
        heads: ``[B]`` head index per env, or ``None`` for the mean of the heads.
        dtype: the matmul dtype (``torch.bfloat16`` for speed on CPUs that have it).
    """

    def __init__(
        self,
        dynamics: ContextualDynamics,
        context: Tensor | None,
        heads: Tensor | None,
        batch: int,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        net = dynamics.module
        if net.ensemble_size != 1:
            raise ValueError("FoldedDynamics needs ensemble_size == 1; ensembles use the generic path")
        core = net.core
        obs_dim, act_dim = net.obs_dim, net.act_dim
        in_mean, in_std = net.input_normalizer.mean, net.input_normalizer.std
        out_mean, out_std = net.delta_normalizer.mean, net.delta_normalizer.std
        first, *hidden = _linears(core.trunk)
        sa = obs_dim + act_dim
        # First layer on raw (s, a): W·((x − μ)/σ) + b = (W/σ)·x + (b − W·μ/σ).
        w_sa = first.weight[:, :sa] / in_std
        bias = first.bias - w_sa @ in_mean
        bias = bias.expand(batch, -1)
        context_flat = context.reshape(batch, -1) if context is not None else None
        if core.context_mode == "input":
            bias = bias + context_flat @ first.weight[:, sa:].T
        # Heads: keep the mean rows; fold the output normaliser; pick (or average) the head.
        head_w = core.heads.weight.view(core.num_heads, 2, obs_dim, -1)[:, 0]  # [K, o, hidden(+C)]
        head_b = core.heads.bias.view(core.num_heads, 2, obs_dim)[:, 0]  # [K, o]
        if heads is None:
            head_w = head_w.mean(0, keepdim=True).expand(batch, -1, -1)
            head_b = head_b.mean(0).expand(batch, -1)
        else:
            head_w, head_b = head_w[heads], head_b[heads]  # [B, o, hidden(+C)], [B, o]
        hidden_size = first.out_features
        if core.context_mode == "heads":
            head_b = head_b + torch.einsum("boc,bc->bo", head_w[..., hidden_size:], context_flat)
        head_w = head_w[..., :hidden_size] * out_std[:, None]
        head_b = head_b * out_std + out_mean
        self.dtype = dtype
        self.w_sa = w_sa.T.to(dtype)  # [o+a, hidden]
        self.first_bias = bias.to(dtype)[:, None]  # [B, 1, hidden]
        self.hidden = [(layer.weight.T.to(dtype), layer.bias.to(dtype)) for layer in hidden]
        self.head_w = head_w.transpose(1, 2).to(dtype)  # [B, hidden, o]
        self.head_b = head_b.to(dtype)[:, None]  # [B, 1, o]

    def __call__(self, state: Tensor, action: Tensor) -> Tensor:
        """``state [B, S, o]``, ``action [B, S, a]`` -> mean ``s' − s`` ``[B, S, o]`` (float32)."""
        x = torch.cat([state, action], dim=-1).to(self.dtype)
        h = F.silu(torch.baddbmm(self.first_bias, x, self.w_sa.expand(x.shape[0], -1, -1)), inplace=True)
        for weight, bias in self.hidden:
            h = F.silu(torch.addmm(bias, h.flatten(0, 1), weight), inplace=True).view_as(h)
        return torch.baddbmm(self.head_b, h, self.head_w).float()
