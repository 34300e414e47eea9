"""The draw rules of :class:`~torchrl_domino.data.ContextBatchSampler`, one small function each.

Paper mapping (DOMINO, NeurIPS 2022, Algorithm 1, "Update dynamics models and encoder"): for each of the
``B`` batch elements

* "sample V* from [0, V_max]; sample {s_t, a_t, s_{t+1}, r_t, τ_t} from D_{u_V*}" → :func:`draw_anchors`:
  a stored trajectory (episode V*, drawn uniformly) and a time ``t`` in it, with its past segment
  ``τ_t`` (``history``) and the ``H_future`` steps ``t..t+F−1`` that ``L_pred`` rolls over (``window``);
* "sample positive trajectories τ⁺ from D_{u_V*}" → :func:`draw_positives`: a segment of another
  trajectory with the same setting, the τ⁺ of ``I_NCE(c_i; T)`` (Eq. 7), else a disjoint segment of the
  anchor's own trajectory;
* "sample negative trajectories {τ⁻_k}_{k=2..K} from D_{u_V≠V*}" → :func:`draw_negatives`: ``K−1``
  segments of trajectories with other settings (Eq. 7);
* Eq. 8, ``I_NCE(c_i; c_j)``: c_j⁺ from the same episode, c_j⁻ from different episodes →
  :func:`draw_same_episode` and :func:`draw_other_episodes`.

Each rule takes the :class:`~torchrl_domino.data.trajectory_index.TrajectoryIndex` and the anchors'
rows (``[B]``) and returns rows and segment end times (the history ending before step ``end``); every
draw goes through ``generator`` (``None``: torch's global RNG), uniform, with replacement across the
batch. The sampler calls them in a fixed order, so one seed gives one batch.

The rules, as the sampler applies them:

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
"""

from __future__ import annotations

import torch
from torch import Tensor
from torchrl.data import SliceSampler

from torchrl_domino.data.trajectory_index import TrajectoryIndex

__all__ = [
    "disjoint_ends",
    "draw_anchors",
    "draw_negatives",
    "draw_other_episodes",
    "draw_positives",
    "draw_same_episode",
    "randint_below",
    "segment_ends",
]


def randint_below(high: Tensor, generator: torch.Generator | None) -> Tensor:
    """Uniform ints in ``[0, high)`` elementwise, for a tensor of bounds ``high ≥ 1`` (any shape).

    ``torch.randint`` takes only a scalar bound; scaling a uniform float is what SliceSampler does for
    its per-trajectory start offsets. The clamp covers ``rand · high`` rounding up to ``high``.
    """
    u = torch.rand(high.shape, device=high.device, generator=generator)
    return (u * high).floor().long().clamp_(max=high - 1)


def segment_ends(
    index: TrajectoryIndex,
    rows: Tensor,
    seg_len: int,
    generator: torch.Generator | None,
    exclude: Tensor | None = None,
) -> Tensor:
    """Uniform end times in ``[min(seg_len, len), len]`` for trajectories ``rows``: a full segment,
    shorter (masked in front) only where the trajectory is.

    Where ``exclude`` (a time per row, or −1 for none) lies in the range and the range has another
    value, that time is never drawn.
    """
    traj_len = index.length[rows]
    low = traj_len.clamp(max=seg_len)
    count = traj_len - low + 1
    if exclude is None:
        return low + randint_below(count, generator)
    skip = (exclude >= low) & (count > 1)
    ends = low + randint_below(count - skip.long(), generator)
    return ends + (skip & (ends >= exclude)).long()


def disjoint_ends(
    index: TrajectoryIndex,
    rows: Tensor,
    span_start: Tensor,
    span_end: Tensor,
    seg_len: int,
    t: Tensor,
    generator: torch.Generator | None,
) -> Tensor:
    """End times of ``seg_len``-segments of trajectories ``rows`` that share no step with
    ``[span_start, span_end)``: uniform over those ending at or before ``span_start`` (masked in
    front when shorter than ``seg_len``) and the full ones starting at or after ``span_end``.

    Where none exists (a trajectory too short around its anchor), the end is drawn as
    :func:`segment_ends` does, other than ``t``.
    """
    traj_len = index.length[rows]
    before_low = span_start.clamp(max=seg_len).clamp(min=1)
    before = (span_start - before_low + 1).clamp(min=0)
    after_low = span_end + seg_len
    after = (traj_len - after_low + 1).clamp(min=0)
    found = before + after > 0
    u = randint_below((before + after).clamp(min=1), generator)
    disjoint = torch.where(u < before, before_low + u, after_low + u - before)
    fallback = segment_ends(index, rows, seg_len, generator, exclude=t)
    return torch.where(found, disjoint, fallback)


def draw_anchors(
    slice_sampler: SliceSampler, storage, index: TrajectoryIndex, batch_size: int, min_history: int
) -> tuple[Tensor, Tensor, Tensor]:
    """Anchors: ``slice_sampler`` draws ``batch_size`` slices of ``min_history + F`` consecutive steps of
    one trajectory (its ``slice_len``); the anchor time ``t`` follows the first ``min_history`` of them
    and the window is the last ``F``.

    Returns ``rows`` ``[B]``, ``t`` ``[B]`` (time in the stored trajectory) and the window's storage
    positions ``[B, F]`` (the first is step ``t``'s).
    """
    slice_len = slice_sampler.slice_len
    flat, _ = slice_sampler.sample(storage, batch_size * slice_len)
    slices = flat[0].reshape(batch_size, slice_len)
    rows = index.row_of_pos[slices[:, 0]]
    if bool((index.length[rows] < slice_len).any()):  # SliceSampler and our index disagree: a bug
        raise RuntimeError("ContextBatchSampler: SliceSampler drew a trajectory shorter than its slice")
    t = (slices[:, 0] - index.start[rows]) % index.num_steps + min_history
    return rows, t, slices[:, min_history:]


def draw_positives(
    index: TrajectoryIndex,
    rows: Tensor,
    span_start: Tensor,
    span_end: Tensor,
    t: Tensor,
    seg_len: int,
    generator: torch.Generator | None,
) -> tuple[Tensor, Tensor]:
    """τ⁺ (Eq. 7): another trajectory of the anchor's setting, drawn among the setting's other rows by
    skipping the anchor's own rank, and a segment end in it (:func:`segment_ends`). An anchor alone in
    its setting gets a segment of its own trajectory sharing no step with ``[span_start, span_end)``
    (its history and window; :func:`disjoint_ends`). Returns ``(rows, ends)``, ``[B]`` each.
    """
    group = index.group[rows]
    count = index.group_count[group]
    first = index.group_start[group]
    alone = count == 1
    u = randint_below((count - 1).clamp(min=1), generator)
    pick = (first + u + (u >= index.rank[rows]).long()).clamp(max=index.order.numel() - 1)
    pos_rows = torch.where(alone, rows, index.order[pick])
    own_ends = disjoint_ends(index, rows, span_start, span_end, seg_len, t, generator)
    pos_ends = torch.where(alone, own_ends, segment_ends(index, pos_rows, seg_len, generator))
    return pos_rows, pos_ends


def draw_negatives(
    index: TrajectoryIndex, rows: Tensor, num: int, seg_len: int, generator: torch.Generator | None
) -> tuple[Tensor, Tensor]:
    """τ⁻ (Eq. 7): ``num`` trajectories per anchor outside its setting's block of ``index.order``
    (independently, so one may repeat), each with a segment end. Returns ``(rows, ends)``, ``[B, num]``."""
    group = index.group[rows]
    count = index.group_count[group].unsqueeze(-1)
    first = index.group_start[group].unsqueeze(-1)
    u = randint_below((index.order.numel() - count).expand(rows.numel(), num), generator)
    neg_rows = index.order[torch.where(u >= first, u + count, u)]
    return neg_rows, segment_ends(index, neg_rows, seg_len, generator)


def draw_same_episode(
    index: TrajectoryIndex,
    rows: Tensor,
    history_start: Tensor,
    t: Tensor,
    history_len: int,
    generator: torch.Generator | None,
) -> Tensor:
    """c_j⁺ (Eq. 8): the end of another ``history_len``-history of the anchor's trajectory that shares no
    transition with the anchor's history ``[history_start, t)`` (:func:`disjoint_ends`). ``[B]``."""
    return disjoint_ends(index, rows, history_start, t, history_len, t, generator)


def draw_other_episodes(
    index: TrajectoryIndex, rows: Tensor, num: int, history_len: int, generator: torch.Generator | None
) -> tuple[Tensor, Tensor]:
    """c_j⁻ (Eq. 8): ``num`` trajectories per anchor other than its own (any setting), each with a
    ``history_len``-history end. Returns ``(rows, ends)``, ``[B, num]``."""
    num_rows = index.order.numel()
    u = randint_below(torch.full((rows.numel(), num), num_rows - 1, device=index.device), generator)
    other_rows = u + (u >= rows.unsqueeze(-1)).long()
    return other_rows, segment_ends(index, other_rows, history_len, generator)
