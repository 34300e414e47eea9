"""The context encoder g_φ of DOMINO (paper Sec. 4.2, Appendix D.1)."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn

from torchrl_domino import keys
from torchrl_domino.modules.history_bodies import history_body
from torchrl_domino.transitions import transition_dim
from torchrl_domino.utils.checks import check_positive_ints


class ContextEncoderNet(nn.Module):
    """``g_φ``: ``history [*, H, D]``, ``history_mask [*, H]`` -> ``context [*, N, m]``.

    A body that reads the history into one vector and ``N`` single-layer heads, one per disentangled
    context vector ``c_i ∈ R^m`` (Appendix D.1: "MLPs with 3 hidden layers and N output heads which
    are single-layer MLPs ... a 10-dimensional vector"). The ``N`` heads are one ``Linear(·, N·m)``
    whose output rows are split per head: the same function as ``N`` separate linear layers, in one
    matmul (the body's last layer).

    ``architecture="mlp"`` is the paper's body (flattened history, 256-128-64 ReLU, as in T-MCL's
    encoder); ``"set"`` is the permutation-invariant one (:mod:`~torchrl_domino.modules.history_bodies`).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        history_len: int = 10,
        num_contexts: int = 1,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] | None = None,
        architecture: str = "mlp",
        **set_options,
    ) -> None:
        super().__init__()
        check_positive_ints(num_contexts=num_contexts, context_dim=context_dim)
        self.num_contexts = num_contexts
        self.context_dim = context_dim
        self.history_len = history_len
        self.architecture = architecture
        self.body = history_body(
            architecture,
            history_len,
            transition_dim(obs_dim, act_dim),
            num_contexts * context_dim,
            hidden_sizes,
            **set_options,
        )

    def forward(self, history: Tensor, mask: Tensor, slots: Tensor | None = None) -> Tensor:
        """``slots`` ``[*, H]``: optional ids of the slots' transitions (equal ids, equal slots), which
        let the ``"set"`` body run φ once per transition; the output is the same."""
        return self.body(history, mask, slots).unflatten(-1, (self.num_contexts, self.context_dim))


class ContextEncoder(TensorDictModule):
    """``g_φ`` as a TensorDictModule: reads ``history``/``history_mask``, writes ``context``.

    ``context`` has shape ``[*batch, num_contexts, context_dim]`` (the paper's N × m, with N the number
    of confounders and m = 10 for DOMINO; ``num_contexts=1`` is the entangled context of MINO and
    T-MCL). Slots where ``history_mask`` is False do not change the output.

    ``architecture``: ``"mlp"``, the paper's flattened-history MLP (``hidden_sizes`` default
    256-128-64), or ``"set"``, a shared per-transition MLP pooled over the valid slots
    (``hidden_sizes`` default 64, after the pool; ``slot_hidden_sizes``, ``slot_features`` and
    ``pooling`` set the rest). See :mod:`~torchrl_domino.modules.history_bodies`.

    Call ``fit_normalizer(history, mask)`` on training data before (or between) training phases;
    the statistics are buffers, saved with the ``state_dict``.

    The tensor-level call is ``encoder.module(history, mask)``.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        history_len: int = 10,
        num_contexts: int = 1,
        context_dim: int = 10,
        hidden_sizes: Sequence[int] | None = None,
        architecture: str = "mlp",
        history_key: NestedKey = keys.HISTORY,
        mask_key: NestedKey = keys.HISTORY_MASK,
        context_key: NestedKey = keys.CONTEXT,
        **set_options,
    ) -> None:
        net = ContextEncoderNet(
            obs_dim,
            act_dim,
            history_len,
            num_contexts,
            context_dim,
            hidden_sizes,
            architecture,
            **set_options,
        )
        super().__init__(net, in_keys=[history_key, mask_key], out_keys=[context_key])
        self.set_options = dict(set_options)

    @property
    def num_contexts(self) -> int:
        return self.module.num_contexts

    @property
    def context_dim(self) -> int:
        return self.module.context_dim

    @property
    def history_len(self) -> int:
        return self.module.history_len

    @property
    def architecture(self) -> str:
        return self.module.architecture

    @property
    def shares_slots(self) -> bool:
        """Whether ``module(history, mask, slots)`` saves work from repeated slots (the set body)."""
        return self.architecture == "set"

    def fit_normalizer(self, history: Tensor, mask: Tensor) -> None:
        """Fits the slot normalisation on ``history [..., H, D]`` where ``mask [..., H]`` is True."""
        self.module.body.normalizer.fit(history, mask)
