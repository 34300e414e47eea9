"""rebuild_history: the histories :class:`HistoryStack` writes online, recomputed offline from stored steps.

DOMINO's context encoder reads the past segment ``τ_t`` of the current episode (Appendix D.1) as ``H``
transitions ``(s_l, a_l, s_{l+1} − s_l)``. Recomputing them from stored trajectories (for training)
means the ``H``-fold stacked tensor need not be stored in a replay buffer; the result is bit-identical
to the online one (the tests check it). The slot layout and the episode-start mask live in
:mod:`torchrl_domino.transitions`.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor

from torchrl_domino.keys import ACTION, OBSERVATION, TRAJ_IDS
from torchrl_domino.transforms.history_ops import flatten_event
from torchrl_domino.transitions import history_slots, transitions
from torchrl_domino.utils.checks import check_positive_ints

__all__ = ["rebuild_history"]


def _episode_starts(
    trajectory: TensorDictBase,
    traj_key: NestedKey | None,
    init_key: NestedKey | None,
    done_key: NestedKey | None,
) -> Tensor:
    """Bool ``[..., T]``: True where a new episode begins (see :func:`rebuild_history`)."""
    batch = trajectory.batch_size
    keys = set(trajectory.keys(True, True))
    start = torch.zeros(batch, dtype=torch.bool, device=trajectory.device)
    start[..., 0] = True

    def flag(key: NestedKey) -> Tensor:
        # [..., T, 1] (or any per-step event shape) -> [..., T]
        return trajectory.get(key).reshape(*batch, -1).any(-1)

    if traj_key is not None and unravel_key(traj_key) in keys:
        ids = trajectory.get(traj_key).reshape(*batch, -1)
        start[..., 1:] |= (ids[..., 1:, :] != ids[..., :-1, :]).any(-1)
    if init_key is not None and unravel_key(init_key) in keys:
        start |= flag(init_key)
    if done_key is not None and unravel_key(done_key) in keys:
        start[..., 1:] |= flag(done_key)[..., :-1]
    return start


def rebuild_history(
    trajectory: TensorDictBase,
    history_len: int,
    observation_key: NestedKey = OBSERVATION,
    action_key: NestedKey = ACTION,
    traj_key: NestedKey | None = TRAJ_IDS,
    init_key: NestedKey | None = "is_init",
    done_key: NestedKey | None = ("next", "done"),
) -> tuple[Tensor, Tensor]:
    """Recomputes offline the ``(history, mask)`` that :class:`HistoryStack` writes online.

    Vectorised over time (a padded ``unfold`` plus a mask from a cumulative max): no Python
    loop over steps.

    Args:
        trajectory: tensordict of shape ``[..., T]`` whose **last** batch dim is time, holding
            ``observation_key`` ``[..., T, *obs]``, ``action_key`` ``[..., T, *act]`` and
            ``("next", observation_key)``. A flat sequence may span several episodes.
        history_len: ``H`` (a positive int).
        observation_key, action_key: as for :class:`HistoryStack`.
        traj_key, init_key, done_key: where episode boundaries are read; ``None`` or a key that
            is absent disables that signal.

    Episode rule: an episode starts at ``t = 0``, at every ``t`` where the trajectory id differs
    from that at ``t − 1`` (``traj_key``, e.g. the collector's ``("collector", "traj_ids")``),
    at every ``t`` where ``init_key`` is True (:class:`~torchrl.envs.InitTracker`), and right
    after every step whose ``done_key`` (``("next", "done")``, terminated or truncated) is True.
    All signals present are OR-ed; on consistent data they agree.

    Replay buffers: a flat ``[N]`` storage (or a sample of it) where the steps of one trajectory
    are contiguous and carry traj ids is just the case ``T = N`` — pass it as is. A
    :class:`~torchrl.data.SliceSampler` sample of ``num_slices`` slices should be reshaped to
    ``[num_slices, slice_len]`` first, since two adjacent slices of the same trajectory would
    otherwise read as one episode. Only the given data is seen: a slice (or a collector batch)
    that starts mid-episode gets histories as if the episode began there (the mask says so);
    to match the online values exactly, rebuild from the whole episode (e.g. ``torch.cat``
    consecutive collector batches along time).

    Returns:
        ``history`` ``[..., T, H, D]`` (dtype of the observation; the action is cast to it) and
        ``mask`` ``[..., T, H]`` bool: the entries :class:`HistoryStack` writes at the root of
        each step ``t``. Its ``("next", ...)`` entries are the root entries of ``t + 1``.
    """
    check_positive_ints(history_len=history_len)
    batch = trajectory.batch_size
    if len(batch) == 0:
        raise ValueError("rebuild_history needs a tensordict with a time dim (shape [..., T])")
    obs = trajectory.get(observation_key)
    next_obs = trajectory.get(unravel_key(("next", observation_key)))
    action = trajectory.get(action_key)
    nb = len(batch)
    obs = flatten_event(obs, obs.ndim - nb)
    next_obs = flatten_event(next_obs, next_obs.ndim - nb)
    action = flatten_event(action, action.ndim - nb)
    slots = transitions(obs, action, next_obs)  # [..., T, D]

    num_steps = batch[-1]
    steps = torch.arange(num_steps, device=slots.device)
    start = _episode_starts(trajectory, traj_key, init_key, done_key)
    # Index of the first step of the episode that step t belongs to.
    episode_first = torch.where(start, steps, 0).cummax(dim=-1).values  # [..., T]

    # With H zero rows in front, rows t..t+H-1 of the padded tensor are transitions t-H..t-1.
    padded = torch.nn.functional.pad(slots, (0, 0, history_len, 0))
    windows = padded.unfold(-2, history_len, 1)[..., :num_steps, :, :].transpose(-1, -2)
    _, mask = history_slots(steps, history_len, episode_first)  # [..., T, H]
    history = torch.where(mask[..., None], windows, torch.zeros((), dtype=windows.dtype))
    return history, mask
