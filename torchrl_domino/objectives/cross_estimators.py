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

The four kernel measures are batch statistics of each head's vectors centred and whitened over the
batch (:func:`whitened`), written per sample so that ``reduction`` applies as to every other term: row
``b`` holds ``b``'s share of the centred inner product, and the rows' mean is the statistic. They read
only the anchors' contexts, so their gradient reaches g_φ and nothing else. What none of them can
prevent, the collapse of all but one head, is measured in ``benchmarks/two_gains.py`` (docs/results.md).

Each is a :class:`CrossEstimator`, the one interface
:class:`~torchrl_domino.objectives.DecomposedInfoNCELoss` calls; :func:`make_cross_estimator` builds one
by name (``loss.cross_estimator``), and a user's own subclass can be handed to the loss instead.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import ClassVar

import torch
from torch import Tensor, nn
from torch.func import functional_call

KERNEL_ESTIMATORS = ("hsic", "nhsic", "dcor", "cca")  # batch statistics of the anchors' contexts alone


def check_cross_weight(weight: float) -> float:
    if weight < 0:
        raise ValueError(f"cross_weight={weight} must be >= 0 (the cross terms are minimised)")
    return weight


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


# ------------------------------------------------------------------ the estimators as objects


@dataclass(frozen=True)
class CrossTerms:
    """What a :class:`CrossEstimator` returns for a batch of ``B`` anchors with ``N`` heads.

    Attributes:
        estimate: ``[B, N, N]``, zero diagonal: the estimate of each ``I(c_i; c_j)`` per sample (its mean
            over the rows is the batch's estimate). The loss logs its batch mean, unweighted, as
            ``infonce_cross``, and its pairs' sum as ``infonce_cross_sum``.
        minimised: ``[B, N, N]``: what Eq. 6 subtracts for each pair, per sample: the loss adds
            ``cross_weight · minimised.sum((-2, -1))`` to each sample's ``−L_NCE``. ``estimate`` itself
            unless the estimator shapes the pressure (``floor`` zeroes the pairs whose mean is below 0).
        losses: further ``loss_*`` entries, each per sample ``[B]`` (the loss reduces them with its
            ``reduction``), that train the estimator's own :attr:`CrossEstimator.critic` and reach
            nothing else: CLUB's ``loss_cross_critic``.
    """

    estimate: Tensor
    minimised: Tensor
    losses: dict[str, Tensor] = field(default_factory=dict)


class CrossEstimator(nn.Module, abc.ABC):
    """An estimator of Eq. 6's cross terms ``Σ_{i≠j} I(c_i; c_j)``, the interface
    :class:`~torchrl_domino.objectives.DecomposedInfoNCELoss` calls.

    The loss calls it once a batch with more than one head (with one there are no pairs):
    ``estimator(context, infonce) -> CrossTerms``, with ``context`` ``[B, N, m]`` the anchors' heads
    ``c_i = g_φ(τ*)_i``, and ``infonce`` ``[B, N, N]`` (zero diagonal) Eq. 8's InfoNCE estimates
    ``I_NCE(c_i; c_j)`` in the loss's ``negatives`` form and ``context_temperature`` when
    :attr:`reads_cross_histories`, else ``None``. A subclass implements :meth:`forward`; one with
    options of its own takes them in its constructor, and :meth:`build` is what
    :func:`make_cross_estimator` calls with the loss's sizes.

    Attributes:
        name: the estimator's name, ``loss.cross_estimator``'s value for the built-in ones.
        reads_cross_histories: whether :meth:`forward` reads Eq. 8's estimates: then the loss encodes
            the ``same_episode`` histories (``c_j⁺``) and, sampled, the ``other_episodes`` (``c_j⁻``),
            and the batch must hold them. Otherwise the estimator reads the anchors' contexts alone.
        critic: the estimator's trained part, the module its ``losses`` fit (CLUB's ``q``), or ``None``:
            the trainers give it an optimiser (with the encoder's step) and a checkpoint entry, through
            ``DecomposedInfoNCELoss.cross_critic``.
    """

    name: ClassVar[str]
    reads_cross_histories: ClassVar[bool] = False

    def __init__(self) -> None:
        super().__init__()
        self.critic: nn.Module | None = None

    @classmethod
    def build(
        cls, num_contexts: int | None = None, context_dim: int | None = None, critic_hidden_size: int = 64
    ) -> CrossEstimator:
        """The estimator for ``num_contexts`` heads of ``context_dim`` (``None``: the encoder does not
        declare it) and a critic of ``critic_hidden_size`` where it has one; these ignore all three."""
        return cls()

    @abc.abstractmethod
    def forward(self, context: Tensor, infonce: Tensor | None = None) -> CrossTerms:
        """``context`` ``[B, N, m]`` and, with :attr:`reads_cross_histories`, Eq. 8's ``infonce``
        ``[B, N, N]`` -> :class:`CrossTerms` (``[B, N, N]`` each, zero diagonals)."""


class InfoNCECross(CrossEstimator):
    """``paper``: Eq. 8 as written, the InfoNCE estimates minimised unclamped (a lower bound that
    minimisation drives far below 0)."""

    name = "paper"
    reads_cross_histories = True

    def forward(self, context: Tensor, infonce: Tensor | None = None) -> CrossTerms:
        if infonce is None:
            raise ValueError(f"cross_estimator={self.name!r} needs Eq. 8's InfoNCE estimates [B, N, N]")
        return CrossTerms(infonce, self.minimised(infonce))

    def minimised(self, infonce: Tensor) -> Tensor:
        return infonce


class FlooredInfoNCECross(InfoNCECross):
    """``floor``: Eq. 8's InfoNCE estimates, each pair's batch mean clamped at 0 from below
    (:func:`floored`)."""

    name = "floor"

    def minimised(self, infonce: Tensor) -> Tensor:
        return floored(infonce)


class ClubCross(CrossEstimator):
    """``club``: CLUB's upper bound with a learned :class:`PairwiseGaussianCritic` (:func:`club_terms`),
    whose NLL is the ``loss_cross_critic`` entry that trains it.

    Args:
        num_contexts: N; ``None`` (an encoder that does not declare it), or 1, builds no critic, and a
            batch with several heads is then an error.
        context_dim: m.
        hidden_size: the critic's width.
    """

    name = "club"

    def __init__(
        self, num_contexts: int | None = None, context_dim: int | None = None, hidden_size: int = 64
    ) -> None:
        super().__init__()
        if num_contexts is not None and num_contexts > 1:
            if context_dim is None:
                raise ValueError("cross_estimator='club' needs context_dim for its critic")
            self.critic = PairwiseGaussianCritic(num_contexts, context_dim, hidden_size)

    @classmethod
    def build(
        cls, num_contexts: int | None = None, context_dim: int | None = None, critic_hidden_size: int = 64
    ) -> ClubCross:
        return cls(num_contexts, context_dim, critic_hidden_size)

    def forward(self, context: Tensor, infonce: Tensor | None = None) -> CrossTerms:
        if self.critic is None:
            raise ValueError(
                "cross_estimator='club' needs the encoder's num_contexts at construction; give the "
                "encoder a num_contexts attribute"
            )
        cross, critic_nll = club_terms(self.critic, context)
        return CrossTerms(cross, cross, {"loss_cross_critic": critic_nll})


class KernelCross(CrossEstimator):
    """A kernel measure of dependence between the whitened heads over the batch's anchors
    (:func:`kernel_dependence_terms`), its :attr:`name` one of :data:`KERNEL_ESTIMATORS`."""

    def forward(self, context: Tensor, infonce: Tensor | None = None) -> CrossTerms:
        cross = kernel_dependence_terms(context, self.name)
        return CrossTerms(cross, cross)


class HSICCross(KernelCross):
    """``hsic``: the biased HSIC of Gaussian kernels at the median-distance bandwidth."""

    name = "hsic"


class NormalisedHSICCross(KernelCross):
    """``nhsic``: HSIC normalised by the heads' self-HSIC (kernel alignment), in [0, 1]."""

    name = "nhsic"


class DistanceCorrelationCross(KernelCross):
    """``dcor``: the squared distance correlation, in [0, 1]."""

    name = "dcor"


class CCACross(KernelCross):
    """``cca``: ``Σ_k ρ_k²``, the squared canonical correlations (the linear kernel on whitened heads)."""

    name = "cca"


class NoCross(CrossEstimator):
    """``none``: no cross term (zero estimates), for ablations."""

    name = "none"

    def forward(self, context: Tensor, infonce: Tensor | None = None) -> CrossTerms:
        batch, num_contexts = context.shape[:2]
        zeros = context.new_zeros(batch, num_contexts, num_contexts)
        return CrossTerms(zeros, zeros)


# The one place a name picks an estimator (``loss.cross_estimator``), in the order errors list them.
_ESTIMATORS: dict[str, type[CrossEstimator]] = {
    cls.name: cls
    for cls in (
        InfoNCECross,
        FlooredInfoNCECross,
        ClubCross,
        HSICCross,
        NormalisedHSICCross,
        DistanceCorrelationCross,
        CCACross,
        NoCross,
    )
}
CROSS_ESTIMATORS = tuple(_ESTIMATORS)


def check_cross_estimator(name: str) -> str:
    if name not in _ESTIMATORS:
        raise ValueError(
            f"cross_estimator={name!r} is not allowed; choose one of {', '.join(CROSS_ESTIMATORS)}"
        )
    return name


def make_cross_estimator(
    name: str, num_contexts: int | None = None, context_dim: int | None = None, critic_hidden_size: int = 64
) -> CrossEstimator:
    """The estimator called ``name`` (one of :data:`CROSS_ESTIMATORS`) for ``num_contexts`` heads of
    ``context_dim`` (:meth:`CrossEstimator.build`); a bad name is a one-line error listing them."""
    return _ESTIMATORS[check_cross_estimator(name)].build(num_contexts, context_dim, critic_hidden_size)


def as_cross_estimator(
    estimator: str | CrossEstimator,
    num_contexts: int | None = None,
    context_dim: int | None = None,
    critic_hidden_size: int = 64,
) -> CrossEstimator:
    """``estimator`` itself if it is a :class:`CrossEstimator`, else :func:`make_cross_estimator` of
    the name."""
    if isinstance(estimator, CrossEstimator):
        return estimator
    if not isinstance(estimator, str):
        raise TypeError(
            f"cross_estimator must be a name ({', '.join(CROSS_ESTIMATORS)}) or a CrossEstimator, "
            f"got {type(estimator).__name__}"
        )
    return make_cross_estimator(estimator, num_contexts, context_dim, critic_hidden_size)
