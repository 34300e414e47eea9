"""ContextBatchSampler: DOMINO's training batches (anchor, window, contrastive pairs) from a replay buffer.

The assembly of three parts: :mod:`~torchrl_domino.data.trajectory_index` checks the storage and indexes
its trajectories, :mod:`~torchrl_domino.data.draw_rules` draws the anchors, windows and contrastive
segments (its docstring maps them to the paper's Algorithm 1), and :meth:`ContextBatchSampler.sample`
gathers the histories they name into one batch.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor
from torchrl.data import ReplayBuffer, SliceSampler

from torchrl_domino import keys
from torchrl_domino.data import draw_rules, shared_factors
from torchrl_domino.data.trajectory_index import TrajectoryIndex, build_trajectory_index, gather_histories
from torchrl_domino.utils.checks import check_positive_ints

__all__ = ["ContextBatchSampler", "positive_other_episode"]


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

    With ``draw_negatives=False``, ``negatives`` and ``other_episodes`` are not drawn (in-batch negatives).

    With ``positives="shared_factor"`` (:mod:`~torchrl_domino.data.shared_factors`) every head has its
    own: ``positive`` has batch size ``[B, n]`` (head ``i``'s τ⁺ shares the anchor's value of confounder
    ``i`` and differs in another), ``negatives`` ``[B, n, K−1]`` (their ``u_i`` differs), and
    ``positive`` also holds the segments' ``confounders_key`` ``[B, n, n]`` and ``shares_factor``
    ``[B, n]`` (False where a head fell back to the setting rule). ``n`` is the number of confounders.

    Each of ``positive``, ``negatives``, ``same_episode`` and ``other_episodes`` also holds
    ``setting_key`` and ``traj_key`` of the trajectory each segment came from (shapes ``[B]`` or
    ``[B, K−1]``; the sub-tensordicts have batch sizes ``[B]``, ``[B, K−1]``, ``[B]``, ``[B, K−1]``,
    and ``window`` has ``[B, F]``), for losses and checks.

    Sampling rules: every draw is uniform, with replacement across the batch, one function of
    :mod:`~torchrl_domino.data.draw_rules` each (anchor, positive with its same-episode fallback,
    negatives, same episode, other episodes); that module's docstring states them exactly.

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
        draw_negatives: ``False`` draws no ``negatives`` and no ``other_episodes``: for a loss that takes
            its negatives from the batch's other anchors
            (:class:`~torchrl_domino.objectives.DecomposedInfoNCELoss` with ``negatives="in_batch"``),
            the batch then costs ``B · (H + L + H)`` gathered transitions instead of
            ``B · (H + (1 + K−1)·L + K·H)``. Ignored with ``contrastive=False``.
        positives: ``"setting"`` (the paper's: τ⁺ from the anchor's setting) or ``"shared_factor"``
            (one τ⁺ and K−1 τ⁻ per confounder, see above; needs ``confounders_key`` stored).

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
        draw_negatives: bool = True,
        positives: str = "setting",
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
        self.draw_negatives = bool(draw_negatives)
        self.positives = shared_factors.check_positives(positives)
        if self.positives == "shared_factor" and confounders_key is None:
            raise ValueError("positives='shared_factor' needs confounders_key: the draws compare confounders")
        if (
            isinstance(min_history, bool)
            or not isinstance(min_history, int)
            or not 0 <= min_history <= history_len
        ):
            raise ValueError(f"min_history={min_history!r} must be an int in [0, history_len={history_len}]")
        self.min_history = min_history
        # Anchors are SliceSampler's draws (strict_length drops what our index drops; it returns indices
        # only; its boundary scan is cached). The contrastive draws ("same setting, another trajectory",
        # "everything but this setting") fit no TorchRL sampler: draw_rules draws them from the index.
        self._slice_sampler = SliceSampler(
            slice_len=self.min_history + self.future_len,
            traj_key=self.traj_key,
            strict_length=True,
            cache_values=True,
            truncated_key=None,
            init_key=None,
        )
        self.generator = generator  # after the SliceSampler: the setter hands it over
        self._table: TrajectoryIndex | None = None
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
            f"min_history={self.min_history}, draw_negatives={self.draw_negatives}, "
            f"positives={self.positives!r})"
        )

    # ------------------------------------------------------------------ trajectory index

    def _current_table(self) -> TrajectoryIndex:
        storage = self.replay_buffer.storage
        cache_key = (len(storage), getattr(self.replay_buffer, "write_count", None))
        if self._table is None or cache_key != self._table_key:
            self._table = build_trajectory_index(
                storage,
                columns={
                    "observation": self.observation_key,
                    "next_observation": self.next_observation_key,
                    "action": self.action_key,
                },
                optional_columns={"confounders": self.confounders_key},
                traj_key=self.traj_key,
                setting_key=self.setting_key,
                min_length=self.min_trajectory_len,
                drop_short=self.drop_short_trajectories,
                two_settings=self.contrastive,
            )
            self._table_key = cache_key
        return self._table

    # ------------------------------------------------------------------ sampling

    def sample(self) -> TensorDictBase:
        """Draws one batch (see the class docstring for keys and shapes)."""
        table = self._current_table()
        gen = self.generator
        b, h, f, k = self.batch_size, self.history_len, self.future_len, self.num_negatives
        seg, m = self.segment_len, self.min_history
        storage = self.replay_buffer.storage
        rows, t, window_pos = draw_rules.draw_anchors(self._slice_sampler, storage, table, b, m)
        if not self.contrastive:
            ((history, history_mask, history_slots),) = gather_histories(table, [(rows, t, h)])
            return self._batch(table, rows, window_pos, history, history_mask, history_slots)
        history_start = (t - h).clamp(min=0)  # the anchor's history and window: [history_start, t + F)
        # the draw order is part of the numerics: one seed, one batch
        pos_rows, pos_ends = draw_rules.draw_positives(table, rows, history_start, t + f, t, seg, gen)
        factored = self.positives == "shared_factor"
        if factored:
            pos_rows, pos_ends, shares = shared_factors.draw_factor_positives(
                table, rows, pos_rows, pos_ends, seg, gen
            )
        sampled = self.draw_negatives
        if sampled:
            neg_rows, neg_ends = draw_rules.draw_negatives(table, rows, k, seg, gen)
            if factored:
                neg_rows, neg_ends = shared_factors.draw_factor_negatives(table, rows, k, neg_rows, seg, gen)
        same_ends = draw_rules.draw_same_episode(table, rows, history_start, t, h, gen)
        if sampled:
            other_rows, other_ends = draw_rules.draw_other_episodes(table, rows, k, h, gen)
        requests = [(rows, t, h), (pos_rows, pos_ends, seg), (rows, same_ends, h)]
        if sampled:
            requests += [(neg_rows, neg_ends, seg), (other_rows, other_ends, h)]
        anchor, positive, same, *drawn_negatives = gather_histories(table, requests)
        out = self._batch(table, rows, window_pos, *anchor)
        out[keys.POSITIVE] = self._tagged(table, list(pos_rows.shape), positive, pos_rows)
        if factored:
            segment_confounders = shared_factors.row_confounders(table)[pos_rows]  # [B, n, n]
            out[unravel_key((keys.POSITIVE, self.confounders_key))] = self._cast(table, segment_confounders)
            out[keys.POSITIVE, keys.SHARES_FACTOR] = shares
        if sampled:
            out[keys.NEGATIVES] = self._tagged(table, list(neg_rows.shape), drawn_negatives[0], neg_rows)
        out[keys.SAME_EPISODE] = self._tagged(table, [b], same, rows)
        if sampled:
            out[keys.OTHER_EPISODES] = self._tagged(table, [b, k], drawn_negatives[1], other_rows)
        return out

    def _tagged(
        self, table: TrajectoryIndex, batch: list[int], histories: tuple[Tensor, Tensor, Tensor], rows: Tensor
    ) -> TensorDict:
        """A contrastive history with the setting and trajectory ids of the trajectories it came from."""
        hist, mask, slots = histories
        return TensorDict(
            {
                keys.HISTORY: hist,
                keys.HISTORY_MASK: mask,
                keys.HISTORY_SLOTS: slots,
                self.setting_key: table.setting[rows],
                self.traj_key: table.traj_id[rows],
            },
            batch_size=batch,
            device=table.device,
        )

    def _batch(
        self,
        table: TrajectoryIndex,
        rows: Tensor,
        window_pos: Tensor,
        history: Tensor,
        history_mask: Tensor,
        history_slots: Tensor,
    ) -> TensorDict:
        """The anchor's part of a batch: its history, window, ids, confounders and storage index."""
        b, f = window_pos.shape
        columns = table.columns
        window = window_pos.reshape(-1)
        anchor_pos = window_pos[:, 0]

        def rows_of(name: str) -> Tensor:  # column ``[N, *event]`` at the window, ``[B, F, *event]``
            column = columns[name]
            return column.index_select(0, window).reshape(b, f, *column.shape[1:])

        out = TensorDict(
            {
                keys.HISTORY: history,
                keys.HISTORY_MASK: history_mask,
                keys.HISTORY_SLOTS: history_slots,
                keys.WINDOW: TensorDict(
                    {
                        keys.OBSERVATION: rows_of("observation"),
                        keys.ACTION: self._cast(table, rows_of("action")),
                        keys.NEXT_OBSERVATION: rows_of("next_observation"),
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

    @staticmethod
    def _cast(table: TrajectoryIndex, x: Tensor) -> Tensor:
        return x.to(table.float_dtype) if x.is_floating_point() else x


def positive_other_episode(batch: TensorDictBase, traj_key: NestedKey = keys.TRAJ_IDS) -> float:
    """The fraction of a batch's positives τ⁺ drawn from another episode than their anchor (the rest
    fell back to a disjoint segment of the anchor's own episode): a diagnostic to log."""
    positive = batch.get(unravel_key((keys.POSITIVE, traj_key)))
    anchor = batch.get(traj_key)
    anchor = anchor.reshape(*anchor.shape, *([1] * (positive.dim() - anchor.dim())))  # per-head positives
    return float((positive != anchor).float().mean())
