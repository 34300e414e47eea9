"""Contexts in two dimensions: PCA and t-SNE (scikit-learn), per head and for all heads together.

DOMINO's context is N vectors of size m (``[*, N, m]``, head c_i at ``[..., i, :]``); the paper's
Figures 3 and 6 embed the concatenation. Each head is projected on its own too, so a plot shows which
head separates which settings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from torch import Tensor

ALL_HEADS = "all heads"


def head_features(contexts: Tensor) -> list[tuple[str, np.ndarray]]:
    """``[(label, features [M, m])]``: one entry per head (``"head 0"``, …), then ``"all heads"``
    (``[M, N·m]``, the paper's concatenation) when there are two or more heads."""
    contexts = contexts.detach().cpu().double()
    heads = [(f"head {i}", contexts[:, i].numpy()) for i in range(contexts.shape[1])]
    if contexts.shape[1] > 1:
        heads.append((ALL_HEADS, contexts.flatten(1).numpy()))
    return heads


@dataclass(frozen=True)
class Projection:
    """Points ``[M, 2]`` and, for PCA, the fraction of the variance each axis explains ``[2]``."""

    points: np.ndarray
    explained: np.ndarray | None = None


def _as_2d_input(features: np.ndarray) -> np.ndarray:
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 2 or features.shape[0] < 2:
        raise ValueError(f"features must be [M >= 2, d]; got shape {list(features.shape)}")
    if features.shape[1] == 1:  # one feature: a second, constant axis keeps the 2-D layout
        features = np.concatenate([features, np.zeros_like(features)], axis=1)
    return features


def pca_2d(features: np.ndarray) -> Projection:
    """The first two principal components of ``features`` ``[M, d]`` (centred, not scaled)."""
    from sklearn.decomposition import PCA

    pca = PCA(n_components=2, svd_solver="full")
    points = pca.fit_transform(_as_2d_input(features))
    return Projection(points, pca.explained_variance_ratio_)


def tsne_2d(features: np.ndarray, seed: int = 0, perplexity: float = 30.0) -> Projection:
    """A 2-D t-SNE embedding of ``features`` ``[M, d]`` (PCA initialisation; the perplexity is capped
    below ``M / 3`` so small sets work)."""
    from sklearn.manifold import TSNE

    features = _as_2d_input(features)
    perplexity = float(min(perplexity, max((features.shape[0] - 1) / 3, 1.0)))
    tsne = TSNE(n_components=2, perplexity=perplexity, init="pca", learning_rate="auto", random_state=seed)
    return Projection(tsne.fit_transform(features))
