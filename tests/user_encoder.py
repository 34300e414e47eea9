"""A context encoder a user might write: a GRU over the history, with only the documented contract
(docs/components.md, "Swapping the context encoder"): a TensorDictModule from history/history_mask to
context, and ``.module(history, mask)``. No num_contexts, context_dim, history_len or fit_normalizer."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import Tensor, nn


class GRUHistoryNet(nn.Module):
    """``[*, H, D], [*, H] -> [*, N, m]``: a GRU over the masked slots (and the mask), then a linear head."""

    def __init__(self, transition_dim: int, num_contexts: int, context_dim: int, hidden: int) -> None:
        super().__init__()
        self.gru = nn.GRU(transition_dim + 1, hidden, batch_first=True)
        self.head = nn.Linear(hidden, num_contexts * context_dim)
        self.shape = (num_contexts, context_dim)

    def forward(self, history: Tensor, mask: Tensor) -> Tensor:
        valid = mask.expand(history.shape[:-1]).unsqueeze(-1).to(history.dtype)
        steps = torch.cat([history * valid, valid], dim=-1)
        batch = steps.shape[:-2]
        _, last = self.gru(steps.reshape(-1, *steps.shape[-2:]))
        return self.head(last[-1]).reshape(*batch, *self.shape)


class GRUContextEncoder(TensorDictModule):
    """``GRUContextEncoder(obs_dim, act_dim, num_contexts=N, **recipe keys)``: a recipe passes the
    encoder group's other keys too (history_len, context_dim, hidden_sizes), used or not."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        num_contexts: int = 1,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] = (32,),
        **unused: object,
    ) -> None:
        net = GRUHistoryNet(2 * obs_dim + act_dim, num_contexts, context_dim, hidden_sizes[0])
        super().__init__(net, in_keys=["history", "history_mask"], out_keys=["context"])
