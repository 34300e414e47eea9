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
* ``hsic``: the Hilbert–Schmidt independence criterion (Gretton et al., ALT 2005) between each pair
  of heads over the batch's anchors, with Gaussian kernels at the median-distance bandwidth; the
  *biased* (V-statistic) estimator ``tr(K H L H) / (B − 1)²``, which is ≥ 0 and, for a characteristic
  kernel, 0 in the population only under independence. It has no critic to train: it measures
  dependence of any form, where the cosine critic measures alignment. Its values are small (a
  deterministic relation between two heads scores about 0.1–0.3), so its weight matters.
* ``nhsic``: HSIC normalised by the heads' self-HSIC (kernel alignment, CKA), in [0, 1]: 1 for heads
  equal up to the kernel's invariances (rotation, scale through the median bandwidth).
* ``dcor``: the squared distance correlation (Székely et al., 2007; the V-statistic), in [0, 1] and 0
  in the population only under independence: the normalised HSIC of the distance kernel, with no
  bandwidth at all.
* ``cca``: HSIC of the linear kernel on whitened heads, ``Σ_k ρ_k²``, the sum of the squared canonical
  correlations between two heads (``m`` for a copy, about ``m²/B`` for independent heads): blind to
  nonlinear dependence, but one term per canonical direction, so not diluted by a head's independent
  directions as a kernel on all ``m`` dimensions is.
* ``none``: no cross term (the decomposition without the disentangling pressure, for ablations).

These four are batch statistics of each head's vectors centred and whitened over the batch
(:func:`whitened`), written per sample so that ``reduction`` applies as to every other term: row ``b``
holds ``b``'s share of the centred inner product, and the rows' mean is the statistic. They read only
the anchors' contexts, so their gradient reaches g_φ and nothing else. What none of them can prevent,
the collapse of all but one head, is measured in ``benchmarks/two_gains.py`` (docs/results.md).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.func import functional_call

CROSS_ESTIMATORS = ("paper", "floor", "club", "hsic", "nhsic", "dcor", "cca", "none")
KERNEL_ESTIMATORS = ("hsic", "nhsic", "dcor", "cca")  # batch statistics of the anchors' contexts alone


def check_cross_weight(weight: float) -> float:
    if weight < 0:
        raise ValueError(f"cross_weight={weight} must be >= 0 (the cross terms are minimised)")
    return weight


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


def _pairwise_squared_distances(heads: Tensor) -> Tensor:
    """``[N, B, m]`` -> ``[N, B, B]``, exactly 0 on the diagonal (a clamped square root has no NaN
    gradient there)."""
    difference = heads.unsqueeze(2) - heads.unsqueeze(1)
    return difference.pow(2).sum(-1)


def gaussian_grams(heads: Tensor) -> Tensor:
    """``exp(−‖x − x'‖² / (2σ²))`` per head, ``[N, B, B]`` from ``[N, B, m]``, with σ each head's
    median pairwise distance over the batch (held fixed in the gradient: a bandwidth, not a feature)."""
    squared = _pairwise_squared_distances(heads)
    rows = heads.shape[1]
    off_diagonal = ~torch.eye(rows, dtype=torch.bool, device=heads.device)
    median = squared.detach()[:, off_diagonal].median(-1).values.clamp_min(1e-12)  # [N] (σ²)
    return torch.exp(-squared / (2 * median.reshape(-1, 1, 1)))


def distance_grams(heads: Tensor) -> Tensor:
    """``−‖x − x'‖`` per head, ``[N, B, B]``: the kernel whose normalised HSIC is distance correlation
    (Sejdinovic et al., 2013; the constant of the full kernel cancels in the centring)."""
    return -_pairwise_squared_distances(heads).clamp_min(1e-12).sqrt()


def whitened(heads: Tensor, relative_eps: float = 1e-4) -> Tensor:
    """Each head's batch of vectors ``[N, B, m]`` centred and whitened (identity covariance over the
    batch), through Cholesky; the gradient flows through the statistics.

    Why: a kernel at one bandwidth sees a head's high-variance directions and is blind to one with a
    thousandth of the variance, where a probe (or the dynamics) still reads a confounder perfectly.
    Without this, the encoder hides each confounder in a low-variance direction of every head and
    the kernel reads independence (measured with ``benchmarks/two_gains.py``). Whitened,
    every direction a linear read can use counts alike. ``relative_eps`` of the mean variance is added
    to the covariance, so a dead direction is not blown up into noise.
    """
    centred = heads - heads.mean(-2, keepdim=True)
    rows, dim = heads.shape[-2], heads.shape[-1]
    covariance = centred.transpose(-2, -1) @ centred / (rows - 1)  # [N, m, m]
    scale = covariance.diagonal(dim1=-2, dim2=-1).mean(-1).clamp_min(1e-12)  # [N]
    eye = torch.eye(dim, dtype=heads.dtype, device=heads.device)
    cholesky = torch.linalg.cholesky(covariance + relative_eps * scale.reshape(-1, 1, 1) * eye)
    return torch.linalg.solve_triangular(cholesky, centred.transpose(-2, -1), upper=False).transpose(-2, -1)


def _centred(gram: Tensor) -> Tensor:
    """``H K H`` with ``H = I − 11ᵀ/B``, for ``[N, B, B]``."""
    gram = gram - gram.mean(-1, keepdim=True)
    return gram - gram.mean(-2, keepdim=True)


def kernel_dependence_terms(context: Tensor, estimator: str) -> Tensor:
    """Per-sample cross terms ``[B, N, N]`` (zero diagonal, symmetric) of ``estimator`` ∈
    :data:`KERNEL_ESTIMATORS`, from the anchors' contexts ``[B, N, m]``; each pair's mean over the
    rows is its statistic (HSIC, normalised HSIC, dCor² or Σ ρ²). In float32 whatever the autocast.
    """
    if estimator not in KERNEL_ESTIMATORS:
        raise ValueError(f"estimator={estimator!r} is not one of {', '.join(KERNEL_ESTIMATORS)}")
    rows = context.shape[0]
    with torch.autocast(context.device.type, enabled=False):
        heads = whitened(context.float().transpose(0, 1))  # [N, B, m]
        if estimator == "cca":
            grams = heads @ heads.transpose(-2, -1)  # linear kernel of whitened heads
        else:
            grams = distance_grams(heads) if estimator == "dcor" else gaussian_grams(heads)
        centred = _centred(grams)
        # row b's share of <K̃_i, K̃_j>: its mean over b is the inner product / B
        shares = torch.einsum("ibc,jbc->bij", centred, centred)  # [B, N, N]
        if estimator in ("hsic", "cca"):
            cross = shares * rows / (rows - 1) ** 2
        else:
            self_inner = centred.pow(2).sum((-2, -1))  # [N]
            norm = (self_inner.unsqueeze(0) * self_inner.unsqueeze(1)).clamp_min(1e-24).sqrt()
            cross = shares * rows / norm
    num_contexts = context.shape[1]
    off_diagonal = ~torch.eye(num_contexts, dtype=torch.bool, device=context.device)
    return cross * off_diagonal
