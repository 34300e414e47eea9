"""The trajectory index of a replay buffer: which stored steps belong to which trajectory and setting.

:func:`build_trajectory_index` validates a flat (1-D) tensordict storage of env steps and indexes its
trajectories, all before any random draw; :func:`gather_histories` rebuilds histories from the stored
transitions through that index. Both serve :class:`~torchrl_domino.data.ContextBatchSampler`, whose
error messages they write.

Histories are not read from the buffer: they are rebuilt in the format of
:class:`~torchrl_domino.transforms.HistoryStack` (slot ``j`` of an ``L``-history ending before step ``e``
is the transition ``k = e − L + j`` as ``(s_k, a_k, s_{k+1} − s_k)``; oldest first), so the buffer need
not hold the ``H``-fold stacked key.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase, is_tensor_collection
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.data import find_start_stop_traj

from torchrl_domino.transitions import history_slots, transitions

__all__ = ["TrajectoryIndex", "build_trajectory_index", "gather_histories"]


class _MissingKeyError(KeyError, ValueError):
    """A missing storage key: a ``KeyError`` (what ``td[key]`` raises) that is also a ``ValueError``."""

    def __str__(self) -> str:  # KeyError would print the message quoted
        return str(self.args[0])


@dataclass
class TrajectoryIndex:
    """Per-trajectory bookkeeping of one storage state (rows = stored trajectories, ``E`` of them)."""

    num_steps: int  # N = len(storage); storage positions wrap modulo N (full circular buffer)
    start: Tensor  # [E] storage position of the first stored step
    length: Tensor  # [E] stored steps
    traj_id: Tensor  # [E]
    setting: Tensor  # [E]
    row_of_pos: Tensor  # [N] row of the trajectory holding each position
    order: Tensor  # [E] rows sorted by setting (stable): each setting's rows are contiguous
    group: Tensor  # [E] index of the row's setting among the distinct settings
    group_start: Tensor  # [G] first position in `order` of each setting
    group_count: Tensor  # [G] trajectories of each setting
    rank: Tensor  # [E] position of the row inside its setting's block of `order`
    columns: dict[str, Tensor]  # storage columns (views), read at sample time
    float_dtype: torch.dtype  # the stored observation dtype: every float output has it
    device: torch.device


def build_trajectory_index(
    storage,
    *,
    columns: Mapping[str, NestedKey],
    traj_key: NestedKey,
    setting_key: NestedKey,
    optional_columns: Mapping[str, NestedKey] | None = None,
    min_length: int = 1,
    drop_short: bool = False,
    two_settings: bool = True,
) -> TrajectoryIndex:
    """Validates the stored data and indexes its trajectories (all checks before any draw).

    ``columns`` (name → key, ``"observation"`` first: its dtype is the float dtype) must be stored;
    ``optional_columns`` are kept when stored. A trajectory is a maximal run of consecutive steps with
    one ``traj_key`` value (:func:`torchrl.data.find_start_stop_traj`, as SliceSampler finds them).
    Trajectories shorter than ``min_length`` raise unless ``drop_short``; ``two_settings`` requires two
    distinct settings. Raises a one-line ``ValueError`` (``KeyError`` too for a missing key).
    """
    num_steps = len(storage)
    if num_steps == 0:
        raise ValueError("ContextBatchSampler: the replay buffer is empty; extend it with env steps")
    if getattr(storage, "ndim", 1) != 1:
        raise ValueError(
            f"ContextBatchSampler needs a 1-D storage (flat env steps), got ndim={storage.ndim}; "
            "extend the buffer with data.reshape(-1)"
        )
    data = storage[:]  # TensorStorage: views, not a copy
    if not is_tensor_collection(data):
        raise ValueError(
            f"ContextBatchSampler needs a tensordict storage (LazyTensorStorage, LazyMemmapStorage), "
            f"got {type(storage).__name__}"
        )
    stored = data.keys(True, True)
    available = sorted(map(str, stored))
    for key in [*columns.values(), traj_key, setting_key]:
        if key not in stored:
            raise _MissingKeyError(
                f"ContextBatchSampler: key {key!r} is not in the replay buffer; stored keys: {available}"
            )
    values = {name: data.get(key) for name, key in columns.items()}
    for name, key in (optional_columns or {}).items():
        if key is not None and key in stored:
            values[name] = data.get(key)
    traj_ids = _scalar_column(data, traj_key, num_steps, allow_column=False)
    settings = _scalar_column(data, setting_key, num_steps, allow_column=True)
    if settings.is_floating_point():
        raise ValueError(
            f"ContextBatchSampler: {setting_key!r} must hold int setting ids, got {settings.dtype}"
        )
    device = traj_ids.device

    # TorchRL's own boundary recovery, with the arguments SliceSampler passes, so that our rows
    # are its trajectories (circular wrap and write cursor included).
    start, _, length = find_start_stop_traj(
        trajectory=traj_ids,
        at_capacity=num_steps == getattr(storage, "max_size", -1),
        cursor=getattr(storage, "_last_cursor_index", None),
    )
    start = start[:, 0]
    num_trajs = start.shape[0]
    # Storage position -> trajectory, built without a loop: each trajectory's positions are
    # start + 0..len-1 (mod N, for the one that may span the wrap point).
    all_rows = torch.repeat_interleave(torch.arange(num_trajs, device=device), length)
    offset = torch.arange(all_rows.numel(), device=device) - (length.cumsum(0) - length)[all_rows]
    positions = (start[all_rows] + offset) % num_steps
    traj_of_pos = torch.empty(num_steps, dtype=torch.long, device=device)
    traj_of_pos[positions] = all_rows

    traj_setting = settings[start]
    changed = settings != traj_setting[traj_of_pos]
    if changed.any():
        pos = int(changed.nonzero()[0, 0])
        row = int(traj_of_pos[pos])
        raise ValueError(
            f"ContextBatchSampler: {setting_key!r} changes inside trajectory "
            f"{traj_key!r}={int(traj_ids[pos])} (from {int(traj_setting[row])} to "
            f"{int(settings[pos])} at storage index {pos}); a trajectory must keep one setting "
            "(are the trajectory ids unique?)"
        )
    _check_lengths(length, traj_ids[start], traj_key, min_length, drop_short)

    distinct, group, group_count = torch.unique(traj_setting, return_inverse=True, return_counts=True)
    if two_settings and distinct.numel() < 2:
        raise ValueError(
            f"ContextBatchSampler: the replay buffer holds a single {setting_key!r} "
            f"({int(distinct[0])}, in {start.numel()} usable trajectories); the negatives of "
            "I_NCE(c; T) need trajectories of at least two distinct settings"
        )
    order = torch.argsort(group, stable=True)
    group_start = group_count.cumsum(0) - group_count
    rank = torch.empty_like(order)
    rank[order] = torch.arange(order.numel(), device=device) - group_start[group[order]]
    return TrajectoryIndex(
        num_steps=num_steps,
        start=start,
        length=length,
        traj_id=traj_ids[start],
        setting=traj_setting,
        row_of_pos=traj_of_pos,
        order=order,
        group=group,
        group_start=group_start,
        group_count=group_count,
        rank=rank,
        columns=values,
        float_dtype=values["observation"].dtype,
        device=device,
    )


def _check_lengths(
    length: Tensor, traj_ids: Tensor, traj_key: NestedKey, min_length: int, drop_short: bool
) -> None:
    long_enough = length >= min_length
    if bool(long_enough.all()):
        return
    short = (~long_enough).nonzero()[:, 0]
    first = int(short[0])
    if not drop_short:
        raise ValueError(
            f"ContextBatchSampler: trajectory {traj_key!r}={int(traj_ids[first])} has "
            f"{int(length[first])} stored steps, fewer than the minimum history_len + future_len = "
            f"{min_length} ({short.numel()} of {length.numel()} trajectories are short); "
            "pass drop_short_trajectories=True to skip them"
        )
    if not bool(long_enough.any()):
        raise ValueError(
            f"ContextBatchSampler: all {length.numel()} trajectories are shorter than the minimum "
            f"history_len + future_len = {min_length} (longest: {int(length.max())} "
            "steps); collect longer trajectories or lower history_len/future_len"
        )


def _scalar_column(data: TensorDictBase, key: NestedKey, num_steps: int, allow_column: bool) -> Tensor:
    # SliceSampler reads the traj ids itself and takes a trailing dim for a storage dim, so they
    # must be [N]; the setting ids only we read, so [N, 1] is accepted too.
    value = data.get(key)
    allowed = [(num_steps,), (num_steps, 1)] if allow_column else [(num_steps,)]
    if value.shape not in allowed:
        raise ValueError(
            f"ContextBatchSampler: {key!r} must hold one value per step, shape "
            f"{' or '.join(map(str, map(list, allowed)))}, got {list(value.shape)} "
            "(squeeze a trailing singleton dim, e.g. TrajCounter's, before extend)"
        )
    return value.reshape(num_steps)


def gather_histories(
    index: TrajectoryIndex, requests: Sequence[tuple[Tensor, Tensor, int]]
) -> list[tuple[Tensor, Tensor, Tensor]]:
    """The histories of trajectories ``rows`` at times ``ends``, for each ``(rows, ends, length)``.

    Slot ``j`` of a ``length``-history is the transition at time ``ends − length + j`` of the
    trajectory, as HistoryStack writes it at the root of step ``ends``: ``(s, a, s' − s)`` with the
    action cast to the observation dtype; slots before the stored trajectory's start are zeros with
    mask False. All requests are gathered together (one ``index_select`` per column: on a 2-core
    CPU each torch op costs more than the arithmetic here, and ``index_select`` is far cheaper than
    advanced indexing with a multi-dim index).

    Returns, per request with ``rows``/``ends`` of shape ``[*S]``: ``history`` ``[*S, length, D]``,
    ``mask`` ``[*S, length]`` and ``slots`` ``[*S, length]`` (storage positions, −1 where masked).
    """
    positions, masks = [], []
    for rows, ends, length in requests:
        slot_time, mask = history_slots(ends, length)  # [*S, length]; slot times from the stored start
        masks.append(mask)
        positions.append((index.start[rows].unsqueeze(-1) + slot_time.clamp(min=0)) % index.num_steps)
    flat_pos = torch.cat([p.reshape(-1) for p in positions])
    flat_mask = torch.cat([m.reshape(-1) for m in masks])
    columns = index.columns
    num = flat_pos.numel()
    obs = columns["observation"].index_select(0, flat_pos).reshape(num, -1)
    next_obs = columns["next_observation"].index_select(0, flat_pos).reshape(num, -1)
    action = columns["action"].index_select(0, flat_pos).reshape(num, -1)
    slots = transitions(obs, action, next_obs)  # [num, D]
    slots.masked_fill_(~flat_mask.unsqueeze(-1), 0)  # slots before a trajectory's start
    chunks = slots.split([p.numel() for p in positions])
    return [
        (chunk.reshape(*pos.shape, -1), mask, torch.where(mask, pos, -1))
        for chunk, pos, mask in zip(chunks, positions, masks, strict=True)
    ]
