"""Per-layer L2 weight decay, as the official code puts it on its dynamics and its context encoder.

The official code (``YaoMarkMu/DOMINO_MB-MetaRL``, ``domino/dynamics/core/utils.py``,
``create_dense_layer``) adds ``wd_l · ½‖W_l‖²`` to the loss for the weight matrix ``W_l`` of each dense
layer ``l`` (biases free), with one coefficient per layer (``run_scripts/run_domino.py``:
``weight_decays`` 2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4 on the dynamics, ``context_weight_decays`` 2.5e-5,
5e-5, 7.5e-5 on the context encoder); the output layers take the last coefficient.

``torch.optim.Adam``'s own ``weight_decay`` is that penalty exactly: it adds ``wd · W`` to the
gradient before Adam's moments, the gradient of ``wd · ½‖W‖²`` (coupled L2, not AdamW's decoupled
decay). So the decay is a parameter group per layer, and nothing is added to the losses.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tensordict.nn import EnsembleModule
from torch import nn


def check_weight_decays(name: str, decays: Sequence[float]) -> None:
    """A one-line error for a negative or non-numeric coefficient."""
    for value in decays:
        if isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
            raise ValueError(f"{name}={list(decays)} is not allowed: each coefficient must be a number >= 0")


def linear_weights(module: nn.Module) -> list[nn.Parameter]:
    """The weight of each ``nn.Linear`` in ``module``, in registration order (input layer first).

    Inside a ``tensordict.nn.EnsembleModule`` the trained weight is the stacked ``[E, out, in]``
    parameter of its ``params_td``, not the template layer's: that one stands in its place.
    """
    stacked: dict[int, nn.Parameter] = {}
    for ensemble in (m for m in module.modules() if isinstance(m, EnsembleModule)):
        for name, template in ensemble.module.named_parameters():
            stacked[id(template)] = ensemble.params_td.get(tuple(name.split(".")))
    return [
        stacked.get(id(layer.weight), layer.weight)
        for layer in module.modules()
        if isinstance(layer, nn.Linear)
    ]


def layer_decay_groups(
    modules: Sequence[nn.Module | None], decayed: nn.Module | None, decays: Sequence[float]
) -> list[dict[str, Any]]:
    """Adam parameter groups over ``modules``' parameters with per-layer decay on ``decayed``'s layers.

    Layer ``l`` of ``decayed`` (its ``nn.Linear`` weights in order, :func:`linear_weights`) takes
    ``decays[min(l, len(decays) − 1)]``: the official rule, where the output layers take the last
    coefficient. Every other parameter (biases, the log-variance bounds, the other modules) is in a
    group without decay. ``decays`` empty: one group, no decay.
    """
    params = list(dict.fromkeys(p for module in modules if module is not None for p in module.parameters()))
    if not decays or decayed is None:
        return [{"params": params}]
    weights = linear_weights(decayed)
    chosen = {id(w) for w in weights}
    groups = [
        {"params": [weight], "weight_decay": float(decays[min(layer, len(decays) - 1)])}
        for layer, weight in enumerate(weights)
    ]
    rest = [p for p in params if id(p) not in chosen]
    return [*groups, {"params": rest, "weight_decay": 0.0}] if rest else groups
