"""ContextBatchSampler: DOMINO's training batches (anchor, window, contrastive pairs) from a replay buffer.

Paper mapping (DOMINO, NeurIPS 2022, Algorithm 1, "Update dynamics models and encoder"): for each of the
``B`` batch elements

* "sample V* from [0, V_max]; sample {s_t, a_t, s_{t+1}, r_t, τ_t} from D_{u_V*}" → the **anchor**: a
  stored trajectory (episode V*, drawn uniformly) and a time ``t`` in it, with its past segment
  ``τ_t = {s_l, a_l}, l = t−H..t−1`` (``history``) and the ``H_future`` steps ``t..t+F−1`` that the
  prediction loss ``L_pred`` rolls the model over (``window``);
* "sample positive trajectories τ⁺ from D_{u_V*}" → ``positive``: a segment of another trajectory with the
  same setting (``setting_id``), the τ⁺ of ``I_NCE(c_i; T)`` (Eq. 7);
* "sample negative trajectories {τ⁻_k}_{k=2..K} from D_{u_V≠V*}" → ``negatives``: ``K−1`` segments of
  trajectories with other settings (Eq. 7);
* Eq. 8, ``I_NCE(c_i; c_j)``: "c_j⁺ sampled from same episode like c_i as the positive example, and c_j⁻
  sampled from different episode as the negative example" → ``same_episode`` (another history of the
  anchor's trajectory, at another time) and ``other_episodes`` (``K−1`` histories of other trajectories,
  any setting).

Histories are not read from the buffer: they are rebuilt from the stored transitions in the format of
:class:`~torchrl_domino.transforms.HistoryStack` (slot ``j`` of an ``L``-history ending before step ``e``
is the transition ``k = e − L + j`` as ``(s_k, a_k, s_{k+1} − s_k)``; oldest first), so the buffer need
not hold the ``H``-fold stacked key.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor
from torchrl.data import ReplayBuffer, SliceSampler, find_start_stop_traj

from torchrl_domino import keys
from torchrl_domino._checks import check_positive_ints
from torchrl_domino.transitions import history_slots, transitions

__all__ = ["ContextBatchSampler", "positive_other_episode"]


class _MissingKeyError(KeyError, ValueError):
    """A missing storage key: a ``KeyError`` (what ``td[key]`` raises) that is also a ``ValueError``."""

    def __str__(self) -> str:  # KeyError would print the message quoted
        return str(self.args[0])


def _randint_below(high: Tensor, generator: torch.Generator | None) -> Tensor:
    """Uniform ints in ``[0, high)`` elementwise, for a tensor of bounds ``high ≥ 1`` (any shape).

    ``torch.randint`` takes only a scalar bound; scaling a uniform float is what SliceSampler does for
    its per-trajectory start offsets. The clamp covers ``rand · high`` rounding up to ``high``.
    """
    u = torch.rand(high.shape, device=high.device, generator=generator)
    return (u * high).floor().long().clamp_(max=high - 1)


@dataclass
class _Table:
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


class ContextBatchSampler:
    """Samples DOMINO training batches from a flat replay buffer of env steps.

    The buffer (e.g. ``TensorDictReplayBuffer(storage=LazyTensorStorage(n))``) holds env steps flat,
    ``[N]``, the steps of one trajectory contiguous, as a :class:`~torchrl.collectors.Collector`'s
    output reshaped to 1-D and ``extend``-ed, or ``env.rollout`` outputs (with a trajectory key, e.g.
    :class:`~torchrl.envs.TrajCounter`'s squeezed to ``[T]``) extended one after another. A full
    circular storage is fine (a trajectory may span the wrap point). Each step must hold
    ``observation_key`` ``[o]``, ``action_key`` ``[a]``, ``("next", observation_key)`` ``[o]``,
    ``setting_key`` ``[]`` (int, from :class:`~torchrl_domino.transforms.ConfounderSampler`) and
    ``traj_key`` ``[]``; ``history`` need not be stored. Observation/action event dims are flattened,
    so ``D = 2·o + a`` as in :class:`~torchrl_domino.transforms.HistoryStack`. A trajectory is a
    maximal run of consecutive steps with one ``traj_key`` value (found by
    :func:`torchrl.data.find_start_stop_traj`, as SliceSampler finds them).

    :meth:`sample` returns a TensorDict with batch size ``[B]`` (``H = history_len``,
    ``F = future_len``, ``L = segment_len``, ``K−1 = num_negatives``); all float entries have the
    stored observation dtype (float actions and confounders are cast to it), all live on the
    storage's device:

    * ``history`` ``[B, H, D]``, ``history_mask`` ``[B, H]``: the anchor's τ_t, transitions
      ``t−H..t−1``, False for the slots before the episode start when ``t < H`` (as HistoryStack
      writes the first steps of an episode, which the planner and the PPO policy act on);
    * ``("window", "observation")`` ``[B, F, *o]``, ``("window", "action")`` ``[B, F, *a]``,
      ``("window", "next_observation")`` ``[B, F, *o]``: the stored steps ``t..t+F−1`` (event shapes as
      stored), i.e. ``s_t..s_{t+F−1}``, ``a_t..a_{t+F−1}``, ``s_{t+1}..s_{t+F}``;
    * ``("positive", "history")`` ``[B, L, D]`` + ``("positive", "history_mask")`` ``[B, L]``: τ⁺ (Eq. 7);
    * ``("negatives", "history")`` ``[B, K−1, L, D]`` + mask ``[B, K−1, L]``: τ⁻_2..τ⁻_K (Eq. 7);
    * ``("same_episode", "history")`` ``[B, H, D]`` + mask ``[B, H]``: the input of c_j⁺ (Eq. 8);
    * ``("other_episodes", "history")`` ``[B, K−1, H, D]`` + mask ``[B, K−1, H]``: the inputs of c_j⁻
      (Eq. 8);
    * ``setting_key`` ``[B]`` and ``traj_key`` ``[B]``: the anchor's setting id and trajectory id;
      ``confounders_key`` ``[B, n]`` (the anchor's u) when the buffer stores it; ``"index"`` ``[B]``: the
      storage index of step ``t`` (TorchRL's name for sampled storage indices).

    Every history above comes with ``history_slots`` (same shape as its mask, int64): the storage
    position of the transition in each slot, −1 where masked. Two slots with one position hold the
    same transition, so a set encoder may run its per-transition network once per position
    (:class:`~torchrl_domino.modules.history_bodies.SetHistoryBody`); nothing else reads them.

    Each of ``positive``, ``negatives``, ``same_episode`` and ``other_episodes`` also holds
    ``setting_key`` and ``traj_key`` of the trajectory each segment came from (shapes ``[B]`` or
    ``[B, K−1]``; the sub-tensordicts have batch sizes ``[B]``, ``[B, K−1]``, ``[B]``, ``[B, K−1]``,
    and ``window`` has ``[B, F]``), for losses and checks.

    Sampling rules (every draw is uniform, with replacement across the batch):

    * **Anchor:** a trajectory, then ``t`` in ``[min_history, len − F]``, i.e. a
      :class:`~torchrl.data.SliceSampler` slice of ``min_history + F`` steps whose last ``F`` are the
      ``window``; ``history`` holds the ``H`` transitions before ``t``, masked where they precede the
      episode. ``min_history=0`` (the default) trains on episode starts down to an empty history;
      ``min_history=H`` is the paper's rule (full histories only). Uniform over trajectories is
      Algorithm 1's "sample V*" (V counts episodes).
    * **Positive:** a trajectory ``≠`` the anchor's with the anchor's ``setting_id``, a segment ending at
      a uniform time in ``[min(L, len), len]``: normally ``L`` full transitions; only if ``L`` exceeds the
      trajectory's length is it shorter, padded in front with zeros and mask False, as HistoryStack early
      in an episode. **Fallback:** when the anchor's setting has a single trajectory in the buffer, a
      segment of the anchor's own trajectory that shares no step with the anchor's history or window
      (ending before the history, or a full segment starting after the window); only when the
      trajectory has no such room, any segment ending at a time other than ``t``. Compare
      ``("positive", traj_key)`` with ``traj_key`` to find these rows (:func:`positive_other_episode`);
      collecting two episodes per setting (``draw_schedule(..., episodes_per_setting=2)``) avoids them.
    * **Negatives:** ``K−1`` trajectories with a setting other than the anchor's (independently, so a
      trajectory may repeat), each a segment as above.
    * **Same episode:** the anchor's trajectory, an ``H``-history sharing no transition with the anchor's
      history (uniform over those that end before it and those that start at or after ``t``); only
      when there is none, any history ending at a time other than ``t``.
    * **Other episodes:** ``K−1`` trajectories other than the anchor's (any setting), each an ``H``-history
      ending at a uniform time in ``[min(H, len), len]``.
    * **Short trajectories** (fewer than ``min_history + F`` steps: an early termination, the cut at a
      collection's end) never give an anchor, but with ``drop_short_trajectories=True`` they still give
      positives, negatives and other-episode histories, masked in front where they are shorter than the
      segment. An env that falls over early then still contributes its setting's negatives.

    Every history the sampler builds lies within one stored trajectory, so it equals the ``history``
    that HistoryStack wrote online at that step (tested), also for a trajectory whose first steps a
    circular buffer has overwritten (its online mask was all True there too).

    Args:
        replay_buffer: a :class:`~torchrl.data.ReplayBuffer` over a 1-D tensor storage
            (``LazyTensorStorage``/``LazyMemmapStorage``). It is read directly from its storage, so
            the buffer's own sampler and transforms are not used.
        history_len: ``H = H_past`` (paper: 10).
        future_len: ``F = H_future`` (paper: 5), the length of the prediction window.
        segment_len: ``L``, the length of the τ⁺/τ⁻ segments; ``None`` means ``history_len`` (they go
            through the same encoder as τ_t).
        num_negatives: ``K−1``, negatives per anchor for both Eq. 7 and Eq. 8 (paper: K = 16).
        batch_size: ``B``.
        traj_key, setting_key, observation_key, action_key: storage keys
            (``("next", observation_key)`` is read too).
        confounders_key: copied for the anchor if the storage has it; ``None`` never copies.
        drop_short_trajectories: trajectories with fewer than ``min_history + F`` stored steps raise a
            ``ValueError`` by default; ``True`` skips them as anchors instead (they still serve as
            contrastive segments, see above). Early terminations, a collector batch that ends
            mid-episode, or a circular buffer that overwrote the start of the oldest trajectory leave
            such stubs, so online training usually wants ``True``.
        generator: drives every random draw (the SliceSampler's too): the same seed and the same
            buffer give the same batch. It must live on the storage's device.
        min_history: the fewest history transitions an anchor has (0 to ``H``; see **Anchor**).
        contrastive: ``False`` draws only what ``L_pred`` reads (``history``, ``window``, the ids,
            ``confounders``, ``index``): no ``positive``/``negatives``/``same_episode``/
            ``other_episodes``, and no need for two settings. For presets without InfoNCE (T-MCL,
            CaDM, no context), which must not fail for want of negatives they never use.

    Raises (from :meth:`sample`, before any draw; one-line messages): ``ValueError`` for an empty or
    non-tensor storage, a missing key (also a ``KeyError``; the message lists the stored keys), a
    setting that changes inside a trajectory, a trajectory shorter than ``H + F`` (its id, length and
    the minimum) or none left after dropping them, and (``contrastive=True`` only) fewer than two
    distinct settings.

    The per-trajectory table is rebuilt only when ``len(storage)`` or the buffer's ``write_count``
    changed since the last call (the latter also catches writes into a full circular buffer); in-place
    edits of stored values (``rb[i] = ...``) are not detected.

    Examples:
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000))
        >>> rb.extend(collector_batch.reshape(-1))
        >>> sampler = ContextBatchSampler(rb, history_len=10, future_len=5, num_negatives=15,
        ...                               batch_size=128, drop_short_trajectories=True)
        >>> batch = sampler.sample()
        >>> batch["history"].shape, batch["negatives", "history"].shape
        (torch.Size([128, 10, 7]), torch.Size([128, 15, 10, 7]))
    """

    def __init__(
        self,
        replay_buffer: ReplayBuffer,
        *,
        history_len: int = 10,
        future_len: int = 5,
        segment_len: int | None = None,
        num_negatives: int = 15,
        batch_size: int = 128,
        traj_key: NestedKey = keys.TRAJ_IDS,
        setting_key: NestedKey = keys.SETTING_ID,
        observation_key: NestedKey = keys.OBSERVATION,
        action_key: NestedKey = keys.ACTION,
        confounders_key: NestedKey | None = keys.CONFOUNDERS,
        drop_short_trajectories: bool = False,
        generator: torch.Generator | None = None,
        contrastive: bool = True,
        min_history: int = 0,
    ) -> None:
        if not hasattr(replay_buffer, "storage"):
            raise ValueError(
                f"replay_buffer must be a torchrl ReplayBuffer, got {type(replay_buffer).__name__}"
            )
        optional = {} if segment_len is None else {"segment_len": segment_len}
        check_positive_ints(
            history_len=history_len,
            future_len=future_len,
            **optional,
            num_negatives=num_negatives,
            batch_size=batch_size,
        )
        self.history_len = history_len
        self.future_len = future_len
        self.segment_len = history_len if segment_len is None else segment_len
        self.num_negatives = num_negatives
        self.batch_size = batch_size
        self.replay_buffer = replay_buffer
        self.traj_key = unravel_key(traj_key)
        self.setting_key = unravel_key(setting_key)
        self.observation_key = unravel_key(observation_key)
        self.next_observation_key = unravel_key(("next", observation_key))
        self.action_key = unravel_key(action_key)
        self.confounders_key = None if confounders_key is None else unravel_key(confounders_key)
        self.drop_short_trajectories = bool(drop_short_trajectories)
        self.contrastive = bool(contrastive)
        if (
            isinstance(min_history, bool)
            or not isinstance(min_history, int)
            or not 0 <= min_history <= history_len
        ):
            raise ValueError(
                f"min_history must be an int in [0, history_len={history_len}], got {min_history!r}"
            )
        self.min_history = min_history
        # The anchor draw is exactly SliceSampler's: a trajectory uniformly, then a slice of H + F
        # steps uniformly inside it; strict_length drops the trajectories our table drops (< H + F
        # steps). truncated_key/init_key None: it returns indices only and never gathers storage
        # entries (we read only the columns we need). cache_values: its boundary scan is cached on
        # the storage's revision. The positives/negatives (same setting as each anchor / other
        # settings, another trajectory than the anchor) do not fit SliceSampler or PromptGroupSampler
        # (which draws groups of steps by key, not "everything but this group"), so they are drawn
        # from the small per-trajectory table below.
        self._slice_sampler = SliceSampler(
            slice_len=self.min_history + self.future_len,
            traj_key=self.traj_key,
            strict_length=True,
            cache_values=True,
            truncated_key=None,
            init_key=None,
        )
        self.generator = generator  # after the SliceSampler: the setter hands it over
        self._table: _Table | None = None
        self._table_key: tuple[int, int | None] | None = None

    @property
    def generator(self) -> torch.Generator | None:
        """The generator of every draw (``None``: torch's global RNG)."""
        return self._generator

    @generator.setter
    def generator(self, generator: torch.Generator | None) -> None:
        if generator is not None and not isinstance(generator, torch.Generator):
            raise ValueError(f"generator must be a torch.Generator or None, got {generator!r}")
        self._generator = generator
        # Sampler._rng is the attribute ReplayBuffer.set_rng sets on its own sampler.
        self._slice_sampler._rng = generator

    @property
    def min_trajectory_len(self) -> int:
        """``min_history + F``: the fewest stored steps a trajectory needs to give an anchor."""
        return self.min_history + self.future_len

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(history_len={self.history_len}, future_len={self.future_len}, "
            f"segment_len={self.segment_len}, num_negatives={self.num_negatives}, "
            f"batch_size={self.batch_size}, traj_key={self.traj_key!r}, "
            f"setting_key={self.setting_key!r}, "
            f"drop_short_trajectories={self.drop_short_trajectories}, contrastive={self.contrastive}, "
            f"min_history={self.min_history})"
        )

    # ------------------------------------------------------------------ trajectory table

    def _current_table(self) -> _Table:
        storage = self.replay_buffer.storage
        cache_key = (len(storage), getattr(self.replay_buffer, "write_count", None))
        if self._table is None or cache_key != self._table_key:
            self._table = self._build_table(storage)
            self._table_key = cache_key
        return self._table

    def _build_table(self, storage) -> _Table:
        """Validates the stored data and indexes its trajectories (all checks before any draw)."""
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
        available = sorted(map(str, data.keys(True, True)))
        needed = [
            self.observation_key,
            self.next_observation_key,
            self.action_key,
            self.traj_key,
            self.setting_key,
        ]
        for key in needed:
            if key not in data.keys(True, True):
                raise _MissingKeyError(
                    f"ContextBatchSampler: key {key!r} is not in the replay buffer; stored keys: {available}"
                )
        columns = {
            "observation": data.get(self.observation_key),
            "next_observation": data.get(self.next_observation_key),
            "action": data.get(self.action_key),
        }
        if self.confounders_key is not None and self.confounders_key in data.keys(True, True):
            columns["confounders"] = data.get(self.confounders_key)
        traj_ids = self._scalar_column(data, self.traj_key, num_steps, allow_column=False)
        settings = self._scalar_column(data, self.setting_key, num_steps, allow_column=True)
        if settings.is_floating_point():
            raise ValueError(
                f"ContextBatchSampler: {self.setting_key!r} must hold int setting ids, got {settings.dtype}"
            )
        device = traj_ids.device

        # TorchRL's own boundary recovery, with the arguments SliceSampler passes, so that our rows
        # are its trajectories (circular wrap and write cursor included).
        at_capacity = num_steps == getattr(storage, "max_size", -1)
        start, _, length = find_start_stop_traj(
            trajectory=traj_ids,
            at_capacity=at_capacity,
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
                f"ContextBatchSampler: {self.setting_key!r} changes inside trajectory "
                f"{self.traj_key!r}={int(traj_ids[pos])} (from {int(traj_setting[row])} to "
                f"{int(settings[pos])} at storage index {pos}); a trajectory must keep one setting "
                "(are the trajectory ids unique?)"
            )

        long_enough = length >= self.min_trajectory_len
        if not bool(long_enough.all()):
            short = (~long_enough).nonzero()[:, 0]
            first = int(short[0])
            if not self.drop_short_trajectories:
                raise ValueError(
                    f"ContextBatchSampler: trajectory {self.traj_key!r}={int(traj_ids[start[first]])} has "
                    f"{int(length[first])} stored steps, fewer than the minimum history_len + future_len = "
                    f"{self.min_trajectory_len} ({short.numel()} of {num_trajs} trajectories are short); "
                    "pass drop_short_trajectories=True to skip them"
                )
            if not bool(long_enough.any()):
                raise ValueError(
                    f"ContextBatchSampler: all {num_trajs} trajectories are shorter than the minimum "
                    f"history_len + future_len = {self.min_trajectory_len} (longest: {int(length.max())} "
                    "steps); collect longer trajectories or lower history_len/future_len"
                )

        distinct, group, group_count = torch.unique(traj_setting, return_inverse=True, return_counts=True)
        if self.contrastive and distinct.numel() < 2:
            raise ValueError(
                f"ContextBatchSampler: the replay buffer holds a single {self.setting_key!r} "
                f"({int(distinct[0])}, in {start.numel()} usable trajectories); the negatives of "
                "I_NCE(c; T) need trajectories of at least two distinct settings"
            )
        order = torch.argsort(group, stable=True)
        group_start = group_count.cumsum(0) - group_count
        rank = torch.empty_like(order)
        rank[order] = torch.arange(order.numel(), device=device) - group_start[group[order]]
        return _Table(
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
            columns=columns,
            float_dtype=columns["observation"].dtype,
            device=device,
        )

    @staticmethod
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

    # ------------------------------------------------------------------ gathering

    def _cast(self, table: _Table, x: Tensor) -> Tensor:
        return x.to(table.float_dtype) if x.is_floating_point() else x

    @staticmethod
    def _rows(column: Tensor, pos: Tensor, shape: tuple[int, ...]) -> Tensor:
        """``column`` ``[N, *event]`` at flat positions ``pos``, as ``[*shape, *event]``."""
        return column.index_select(0, pos).reshape(*shape, *column.shape[1:])

    def _histories(
        self, table: _Table, requests: list[tuple[Tensor, Tensor, int]]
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
            positions.append((table.start[rows].unsqueeze(-1) + slot_time.clamp(min=0)) % table.num_steps)
        flat_pos = torch.cat([p.reshape(-1) for p in positions])
        flat_mask = torch.cat([m.reshape(-1) for m in masks])
        columns = table.columns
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

    def _segment_ends(
        self, table: _Table, rows: Tensor, exclude: Tensor | None = None, length: int | None = None
    ) -> Tensor:
        """Uniform end times in ``[min(L, len), len]`` for trajectories ``rows`` (``L = length``,
        default ``segment_len``).

        Where ``exclude`` (a time per row, or −1 for none) lies in the range and the range has another
        value, that time is never drawn.
        """
        seg_len = self.segment_len if length is None else length
        traj_len = table.length[rows]
        low = traj_len.clamp(max=seg_len)
        count = traj_len - low + 1
        if exclude is None:
            return low + _randint_below(count, self.generator)
        skip = (exclude >= low) & (count > 1)
        ends = low + _randint_below(count - skip.long(), self.generator)
        return ends + (skip & (ends >= exclude)).long()

    def _disjoint_ends(
        self, table: _Table, rows: Tensor, span_start: Tensor, span_end: Tensor, seg_len: int, t: Tensor
    ) -> Tensor:
        """End times of ``seg_len``-segments of trajectories ``rows`` that share no step with
        ``[span_start, span_end)``: uniform over those ending at or before ``span_start`` (masked in
        front when shorter than ``seg_len``) and the full ones starting at or after ``span_end``.

        Where none exists (a trajectory too short around its anchor), the end is drawn as
        :meth:`_segment_ends` does, other than ``t``.
        """
        traj_len = table.length[rows]
        before_low = span_start.clamp(max=seg_len).clamp(min=1)
        before = (span_start - before_low + 1).clamp(min=0)
        after_low = span_end + seg_len
        after = (traj_len - after_low + 1).clamp(min=0)
        found = before + after > 0
        u = _randint_below((before + after).clamp(min=1), self.generator)
        disjoint = torch.where(u < before, before_low + u, after_low + u - before)
        fallback = self._segment_ends(table, rows, exclude=t, length=seg_len)
        return torch.where(found, disjoint, fallback)

    # ------------------------------------------------------------------ sampling

    def sample(self) -> TensorDictBase:
        """Draws one batch (see the class docstring for keys and shapes)."""
        table = self._current_table()
        storage = self.replay_buffer.storage
        gen = self.generator
        b, h, f, k = self.batch_size, self.history_len, self.future_len, self.num_negatives
        device = table.device

        # -- anchor: SliceSampler draws `min_history + F` consecutive steps of one trajectory: the
        #    anchor time t follows the first `min_history` of them, the window is the last F. The
        #    history before t has H slots, masked in front where t < H (an episode's first steps).
        m = self.min_history
        index, _ = self._slice_sampler.sample(storage, b * (m + f))
        slices = index[0].reshape(b, m + f)
        rows = table.row_of_pos[slices[:, 0]]
        if bool((table.length[rows] < m + f).any()):  # SliceSampler and our table disagree: a bug
            raise RuntimeError("ContextBatchSampler: SliceSampler drew a trajectory shorter than its slice")
        t = (slices[:, 0] - table.start[rows]) % table.num_steps + m
        anchor_pos = slices[:, m]
        window_pos = slices[:, m:]
        if not self.contrastive:
            ((history, history_mask, history_slots),) = self._histories(table, [(rows, t, h)])
            return self._batch(table, rows, anchor_pos, window_pos, history, history_mask, history_slots)
        history_start = (t - h).clamp(min=0)  # the anchor's history and window: [history_start, t + F)

        # -- positive (Eq. 7): another trajectory of the anchor's setting, drawn among the setting's
        #    other `count - 1` rows by skipping the anchor's own rank. Alone in its setting: a segment
        #    of its own trajectory that shares no step with the anchor's history or window.
        group = table.group[rows]
        count = table.group_count[group]
        first = table.group_start[group]
        alone = count == 1
        u = _randint_below((count - 1).clamp(min=1), gen)
        pick = (first + u + (u >= table.rank[rows]).long()).clamp(max=table.order.numel() - 1)
        pos_rows = torch.where(alone, rows, table.order[pick])
        own_ends = self._disjoint_ends(table, rows, history_start, t + f, self.segment_len, t)
        pos_ends = torch.where(alone, own_ends, self._segment_ends(table, pos_rows))

        # -- negatives (Eq. 7): K-1 trajectories outside the anchor's setting block of `order`
        num_rows = table.order.numel()
        u = _randint_below((num_rows - count).unsqueeze(-1).expand(b, k), gen)
        neg_rows = table.order[torch.where(u >= first.unsqueeze(-1), u + count.unsqueeze(-1), u)]
        neg_ends = self._segment_ends(table, neg_rows)

        # -- same episode (Eq. 8, c_j+): another H-history of the anchor's trajectory, sharing no
        #    transition with the anchor's history [history_start, t)
        same_ends = self._disjoint_ends(table, rows, history_start, t, h, t)

        # -- other episodes (Eq. 8, c_j-): K-1 trajectories other than the anchor's, any setting
        u = _randint_below(torch.full((b, k), num_rows - 1, device=device), gen)
        other_rows = u + (u >= rows.unsqueeze(-1)).long()
        other_length = table.length[other_rows]
        other_low = other_length.clamp(max=h)
        other_ends = other_low + _randint_below(other_length - other_low + 1, gen)

        anchor, positive, negatives, same, others = self._histories(
            table,
            [
                (rows, t, h),
                (pos_rows, pos_ends, self.segment_len),
                (neg_rows, neg_ends, self.segment_len),
                (rows, same_ends, h),
                (other_rows, other_ends, h),
            ],
        )

        def tagged(
            batch: list[int], histories: tuple[Tensor, Tensor, Tensor], source_rows: Tensor
        ) -> TensorDict:
            hist, mask, slots = histories
            return TensorDict(
                {
                    keys.HISTORY: hist,
                    keys.HISTORY_MASK: mask,
                    keys.HISTORY_SLOTS: slots,
                    self.setting_key: table.setting[source_rows],
                    self.traj_key: table.traj_id[source_rows],
                },
                batch_size=batch,
                device=device,
            )

        out = self._batch(table, rows, anchor_pos, window_pos, *anchor)
        out.update(
            {
                keys.POSITIVE: tagged([b], positive, pos_rows),
                keys.NEGATIVES: tagged([b, k], negatives, neg_rows),
                keys.SAME_EPISODE: tagged([b], same, rows),
                keys.OTHER_EPISODES: tagged([b, k], others, other_rows),
            }
        )
        return out

    def _batch(
        self,
        table: _Table,
        rows: Tensor,
        anchor_pos: Tensor,
        window_pos: Tensor,
        history: Tensor,
        history_mask: Tensor,
        history_slots: Tensor,
    ) -> TensorDict:
        """The anchor's part of a batch: its history, window, ids, confounders and storage index."""
        b, f = window_pos.shape
        columns = table.columns
        window = window_pos.reshape(-1)
        out = TensorDict(
            {
                keys.HISTORY: history,
                keys.HISTORY_MASK: history_mask,
                keys.HISTORY_SLOTS: history_slots,
                keys.WINDOW: TensorDict(
                    {
                        keys.OBSERVATION: self._rows(columns["observation"], window, (b, f)),
                        keys.ACTION: self._cast(table, self._rows(columns["action"], window, (b, f))),
                        keys.NEXT_OBSERVATION: self._rows(columns["next_observation"], window, (b, f)),
                    },
                    batch_size=[b, f],
                    device=table.device,
                ),
                self.setting_key: table.setting[rows],
                self.traj_key: table.traj_id[rows],
                "index": anchor_pos,
            },
            batch_size=[b],
            device=table.device,
        )
        if "confounders" in columns:
            out.set(self.confounders_key, self._cast(table, columns["confounders"][anchor_pos]))
        return out


def positive_other_episode(batch: TensorDictBase, traj_key: NestedKey = keys.TRAJ_IDS) -> float:
    """The fraction of a batch's positives τ⁺ drawn from another episode than their anchor (the rest
    fell back to a disjoint segment of the anchor's own episode): a diagnostic to log."""
    positive_key = unravel_key((keys.POSITIVE, traj_key))
    return float((batch.get(positive_key) != batch.get(traj_key)).float().mean())
