"""Which setting each episode gets: draw_schedule, and the shard of a list that one worker cycles through.

The paper samples the confounders at the start of every episode, from the train set while training
and from the test set at evaluation (Sec. 3, Appendix C). A collection that spreads a drawn list of
settings over workers uses these: :func:`draw_schedule` draws the list (without replacement), and a
:class:`~torchrl_domino.transforms.ConfounderSampler` built with ``settings_shard=(i, W)`` cycles
through :func:`shard_indices` of it. This module is a leaf (numpy and ``domino_envs`` only).
"""

from __future__ import annotations

import numpy as np

from domino_envs import SPLITS, ConfounderSpace, Setting
from torchrl_domino.utils.checks import check_positive_ints

__all__ = ["check_shard", "check_split", "draw_schedule", "shard_indices"]


def check_split(split: str) -> str:
    """Returns ``split`` if it is ``"train"`` or ``"test"``; else a one-line ``ValueError``."""
    if split not in SPLITS:
        raise ValueError(f"split={split!r} is not allowed; choose one of {SPLITS}")
    return split


def check_shard(shard: tuple[int, int] | None) -> tuple[int, int] | None:
    """``settings_shard`` as ``(index, count)`` ints with ``0 <= index < count`` (or ``None``)."""
    if shard is None:
        return None
    index, count = (int(v) for v in shard)
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"settings_shard={tuple(shard)!r} must be (index, count) with 0 <= index < count")
    return index, count


def shard_indices(num_settings: int, shard: tuple[int, int] | None) -> list[int]:
    """The positions of a ``num_settings`` list that a sampler with ``shard`` cycles through."""
    if shard is None:
        return list(range(num_settings))
    index, count = shard
    own = list(range(index, num_settings, count))
    return own or [index % num_settings]  # a list shorter than the shard count: share an entry


def draw_schedule(
    space: ConfounderSpace,
    split: str,
    num_episodes: int,
    episodes_per_setting: int = 1,
    generator: np.random.Generator | None = None,
) -> list[Setting]:
    """The settings of ``num_episodes`` episodes: ``ceil(num_episodes / episodes_per_setting)``
    settings of ``split`` drawn uniformly *without* replacement (every setting once before any
    repeats, when more are needed than the split has), each repeated ``episodes_per_setting`` times
    in a row.

    Uniform random draws with replacement can put every episode of a short collection in one
    setting (two workers drawing the same of 25 settings: 4 %), and InfoNCE then has no negatives;
    drawing without replacement gives ``min(ceil(num_episodes / episodes_per_setting), n)``
    distinct settings.
    """
    check_positive_ints(num_episodes=num_episodes, episodes_per_setting=episodes_per_setting)
    candidates = space.settings(check_split(split))
    rng = generator if generator is not None else np.random.default_rng()
    needed = -(-num_episodes // episodes_per_setting)
    order: list[int] = []
    while len(order) < needed:
        order += rng.permutation(len(candidates)).tolist()
    chosen = [candidates[i] for i in order[:needed]]
    return [s for s in chosen for _ in range(episodes_per_setting)][:num_episodes]
