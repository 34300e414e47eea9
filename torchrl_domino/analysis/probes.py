"""The head × confounder probe matrix: how much of each confounder a linear probe reads off each head.

The probe is :mod:`torchrl_domino.analysis.probing`'s ridge regression (standardised features, unpenalised
intercept), as ``benchmarks/identifiability.py`` and ``benchmarks/disentanglement.py`` use it. Two
scores per (head, confounder):

* **unseen train settings**: leave one train setting out, fit on the others, predict it; R² over all
  predictions (:func:`~torchrl_domino.analysis.probing.leave_one_group_out_r2`). A probe scored on other
  episodes of the settings it was fitted on could score well by telling the few settings apart; this one
  must carry over to a setting it never saw;
* **test settings**: fitted on every train setting, scored on the test settings (extrapolation: the
  test values lie outside the train range).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torchrl_domino.analysis.collecting import ContextPoints
from torchrl_domino.analysis.probing import leave_one_group_out_r2, ridge_r2
from torchrl_domino.analysis.projections import ALL_HEADS


@dataclass(frozen=True)
class HeadProbes:
    """R² ``[R, n]`` per row (``"head 0"``, …, and ``"all heads"`` for N ≥ 2) and confounder ``names``."""

    names: tuple[str, ...]
    rows: tuple[str, ...]
    unseen_train: Tensor
    test: Tensor


def probe_heads(points: ContextPoints, names: tuple[str, ...], ridge: float = 1.0) -> HeadProbes:
    """Ridge probes from each head (and all heads together) to every confounder; see the module doc.

    NaN where a score is undefined: fewer than two train settings, no test points, or a confounder
    constant over the scored points.
    """
    contexts, targets = points.contexts.double(), points.confounders.double()
    train, test = ~points.is_test, points.is_test
    features = [contexts[:, i] for i in range(contexts.shape[1])]
    rows = [f"head {i}" for i in range(contexts.shape[1])]
    if contexts.shape[1] > 1:
        features.append(contexts.flatten(1))
        rows.append(ALL_HEADS)
    nan = torch.full((len(names),), float("nan"), dtype=torch.float64)
    unseen, extrapolated = [], []
    for x in features:
        if bool(train.any()):
            unseen.append(leave_one_group_out_r2(x[train], targets[train], points.setting_ids[train], ridge))
        else:
            unseen.append(nan)
        if bool(train.any()) and int(test.sum()) > 1:
            extrapolated.append(ridge_r2(x[train], targets[train], x[test], targets[test], ridge))
        else:
            extrapolated.append(nan)
    return HeadProbes(tuple(names), tuple(rows), torch.stack(unseen), torch.stack(extrapolated))
