"""Estimators of the cross terms Σ_{i≠j} I(c_i; c_j) that DOMINO minimises (paper Eq. 6 and 8).

* ``paper``: Eq. 8 as written, the InfoNCE estimate with ``c_j⁺`` from the same episode and ``c_j⁻``
  from other episodes. InfoNCE is a *lower* bound: minimising it has no floor at independence, and the
  encoder can push it far below 0 by making ``c_j⁺`` *less* similar to ``c_i`` than the negatives are,
  which is dependence (docs/results.md has the measured collapse).
* ``floor``: the same estimates, each batch-mean clamped at 0 from below: no gain past "no detected
  dependence". A fixed cosine critic cannot see dependence in rotated subspaces, so two heads may still
  encode one confounder while the term reads 0.
* ``club``: CLUB (Cheng et al., ICML 2020), an *upper* bound whose minimum is independence:
  ``I_CLUB(c_i; c_j) = E_p(c_i,c_j)[log q(c_j | c_i)] − E_p(c_i)p(c_j)[log q(c_j | c_i)]`` with a learned
  Gaussian ``q`` per ordered pair of heads. ``q`` is fitted by maximum likelihood on the batch's
  (detached) pairs, ``loss_cross_critic``; the encoder minimises the estimate through ``q`` with ``q``'s
  parameters held fixed, so the two objectives never mix. Contexts are compared on the unit sphere, the
  geometry the InfoNCE critics use, so rescaling a head cannot fake independence.
* ``none``: no cross term (the decomposition without the disentangling pressure, for ablations).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.func import functional_call

CROSS_ESTIMATORS = ("paper", "floor", "club", "none")


def check_cross_estimator(name: str) -> str:
    if name not in CROSS_ESTIMATORS:
        raise ValueError(
            f"cross_estimator={name!r} is not allowed; choose one of {', '.join(CROSS_ESTIMATORS)}"
        )
    return name


def floored(cross: Tensor) -> Tensor:
    """Per-sample cross terms ``[B, N, N]`` with the pairs whose batch-mean estimate is below 0
    zeroed: their mean over the batch is ``Σ max(mean_b I(c_i; c_j), 0)``, so every reduction agrees."""
    return cross * (cross.detach().mean(0) > 0)


class PairwiseGaussianCritic(nn.Module):
    """CLUB's variational ``q(c_j | c_i)``, one diagonal Gaussian per ordered pair ``i ≠ j``.

    One MLP of ``[c_i, one-hot(pair)]`` gives the mean and log-variance of ``c_j``: ``[*, P, m]`` each,
    with ``P = N(N − 1)`` pairs in ``pairs`` order.

    Args:
        num_contexts: N.
        context_dim: m.
        hidden_size: width of the two hidden layers.
    """

    def __init__(self, num_contexts: int, context_dim: int, hidden_size: int = 64) -> None:
        super().__init__()
        pairs = [(i, j) for i in range(num_contexts) for j in range(num_contexts) if i != j]
        self.register_buffer("pairs", torch.tensor(pairs, dtype=torch.long).reshape(-1, 2), persistent=False)
        self.net = nn.Sequential(
            nn.Linear(context_dim + len(pairs), hidden_size),
            nn.ReLU(),
            nn.Linear(hidden_size, hidden_size),
            nn.ReLU(),
            nn.Linear(hidden_size, 2 * context_dim),
        )

    def forward(self, query: Tensor) -> tuple[Tensor, Tensor]:
        """``query`` ``[B, P, m]`` (c_i of each pair) -> mean and log-variance of c_j, ``[B, P, m]``."""
        pair_code = torch.eye(self.pairs.shape[0], dtype=query.dtype, device=query.device)
        pair_code = pair_code.expand(*query.shape[:-1], -1)
        mean, log_var = self.net(torch.cat([query, pair_code], dim=-1)).float().chunk(2, dim=-1)
        # sigma >= e^-2 on the unit sphere: a confident critic cannot blow the estimate up by 1e4
        return mean, log_var.clamp(-4.0, 4.0)


def _on_sphere(context: Tensor) -> Tensor:
    return nn.functional.normalize(context, dim=-1)


def club_terms(critic: PairwiseGaussianCritic, context: Tensor) -> tuple[Tensor, Tensor]:
    """CLUB estimates ``[B, N, N]`` (zero diagonal) for the encoder, and the critic's NLL ``[B]``.

    ``context`` ``[B, N, m]``. The estimate uses every other sample of the batch as a draw from the
    product of marginals (CLUB's full estimator); the log-variance terms cancel between its two parts.
    """
    unit = _on_sphere(context)
    i, j = critic.pairs[:, 0], critic.pairs[:, 1]
    query, target = unit[:, i], unit[:, j]  # [B, P, m]

    # The critic learns q on detached contexts: its loss never moves the encoder.
    mean, log_var = critic(query.detach())
    nll = 0.5 * (((target.detach() - mean) ** 2) * (-log_var).exp() + log_var).sum(-1).mean(-1)

    # The encoder's estimate goes through q with q's parameters held fixed.
    fixed = {name: p.detach() for name, p in critic.named_parameters()}
    mean, log_var = functional_call(critic, fixed, (query,))
    precision = (-log_var).exp()  # [B, P, m]
    positive = -0.5 * ((target - mean) ** 2 * precision).sum(-1)  # [B, P]
    # c_j of every sample b' under the q of sample b: [B (b), B (b'), P]
    all_pairs = -0.5 * ((target.unsqueeze(0) - mean.unsqueeze(1)) ** 2 * precision.unsqueeze(1)).sum(-1)
    estimate = positive - all_pairs.mean(1)  # [B, P]
    num_contexts = context.shape[1]
    cross = context.new_zeros(context.shape[0], num_contexts, num_contexts)
    cross[:, i, j] = estimate
    return cross, nll
