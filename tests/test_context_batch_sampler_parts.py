"""The parts of ContextBatchSampler, each alone: the trajectory index, every draw rule, the gather."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

from torchrl_domino import keys
from torchrl_domino.data import draw_rules
from torchrl_domino.data.trajectory_index import build_trajectory_index, gather_histories

# stored episodes in order: (trajectory id, steps, setting); setting 9 has one trajectory
EPISODES = [(5, 12, 1), (6, 8, 1), (7, 15, 9), (8, 10, 4), (3, 9, 4)]
COLUMNS = {
    "observation": keys.OBSERVATION,
    "next_observation": ("next", keys.OBSERVATION),
    "action": keys.ACTION,
}
B = 400


def storage_of(episodes=EPISODES, capacity: int = 200) -> LazyTensorStorage:
    """Steps whose observation is ``(trajectory id, time)`` and action ``time``."""
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity))
    for traj_id, steps, setting in episodes:
        time = torch.arange(steps, dtype=torch.float32)
        obs = torch.stack([torch.full_like(time, traj_id), time], -1)
        td = {keys.OBSERVATION: obs, ("next", keys.OBSERVATION): obs + torch.tensor([0.0, 1.0])}
        td |= {keys.ACTION: time.unsqueeze(-1), keys.TRAJ_IDS: torch.full((steps,), traj_id)}
        buffer.extend(TensorDict({**td, keys.SETTING_ID: torch.full((steps,), setting)}, batch_size=[steps]))
    return buffer.storage


def index_of(storage=None, **kwargs):
    kwargs = {"min_length": 1, **kwargs}
    storage = storage_of() if storage is None else storage
    return build_trajectory_index(
        storage, columns=COLUMNS, traj_key=keys.TRAJ_IDS, setting_key=keys.SETTING_ID, **kwargs
    )


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def anchors(index, history_len: int = 3, future_len: int = 2):
    """Anchor rows of every trajectory and every valid time ``t``, with their history start."""
    rows = torch.repeat_interleave(torch.arange(len(EPISODES)), B // len(EPISODES))
    t = draw_rules.randint_below(index.length[rows] - future_len + 1, gen(1))
    return rows, t, (t - history_len).clamp(min=0)


def test_index_rows_settings_groups_and_wrap():
    index = index_of()
    assert index.start.tolist() == [0, 12, 20, 35, 45] and index.length.tolist() == [12, 8, 15, 10, 9]
    assert index.traj_id.tolist() == [5, 6, 7, 8, 3] and index.setting.tolist() == [1, 1, 9, 4, 4]
    assert index.row_of_pos.tolist() == [r for r, (_, n, _) in enumerate(EPISODES) for _ in range(n)]
    assert index.order.tolist() == [0, 1, 3, 4, 2]  # setting 1, then 4, then 9
    assert index.group_count.tolist() == [2, 2, 1] and index.rank.tolist() == [0, 1, 0, 0, 1]
    wrapped = index_of(storage_of(capacity=50))  # 54 steps: trajectory 3 wraps, 5 loses 4 steps
    assert wrapped.traj_id.tolist() == [3, 5, 6, 7, 8] and wrapped.length.tolist() == [9, 8, 8, 15, 10]
    assert wrapped.start.tolist() == [45, 4, 12, 20, 35]
    assert wrapped.row_of_pos[:4].tolist() == [0] * 4 and wrapped.row_of_pos[45:].tolist() == [0] * 5


def test_index_checks_lengths_and_settings():
    with pytest.raises(ValueError, match="has 8 stored steps, fewer than"):
        index_of(min_length=9)
    assert index_of(min_length=9, drop_short=True).length.numel() == 5  # short ones stay indexed
    with pytest.raises(ValueError, match="single"):
        index_of(storage_of(EPISODES[:2]))
    assert index_of(storage_of(EPISODES[:2]), two_settings=False).group_count.tolist() == [2]


def test_gather_histories_is_history_stack_layout():
    index = index_of()
    ((history, mask, slots),) = gather_histories(index, [(torch.tensor([2, 2]), torch.tensor([1, 15]), 3)])
    assert mask.tolist() == [[False, False, True], [True, True, True]]
    assert slots.tolist() == [[-1, -1, 20], [32, 33, 34]]
    assert history[0, :2].eq(0).all() and history[0, 2].tolist() == [7.0, 0.0, 0.0, 0.0, 1.0]
    assert history[1, :, 1].tolist() == [12.0, 13.0, 14.0]  # (s, a, s' − s): times 12..14


def test_randint_below_covers_every_value_below_its_bound():
    high = torch.tensor([1, 3, 7]).expand(2000, 3)
    u = draw_rules.randint_below(high, gen())
    assert [sorted(set(col.tolist())) for col in u.T] == [[0], [0, 1, 2], list(range(7))]


def test_segment_ends_are_full_unless_the_trajectory_is_short_and_skip_exclude():
    index = index_of()
    rows = torch.arange(5).repeat(B)
    ends = draw_rules.segment_ends(index, rows, 9, gen())
    length = index.length[rows]
    assert ((ends >= length.clamp(max=9)) & (ends <= length)).all()
    assert set(ends[rows == 1].tolist()) == {8}  # 8 steps < 9: the whole trajectory, masked in front
    excluded = draw_rules.segment_ends(index, rows, 9, gen(), exclude=torch.full_like(rows, 10))
    assert not (excluded[rows == 2] == 10).any() and (excluded[rows == 1] == 8).all()


def test_anchors_are_slices_of_one_trajectory():
    storage, index = storage_of(), index_of(min_length=5)
    sampler = SliceSampler(slice_len=5, traj_key=keys.TRAJ_IDS, strict_length=True, cache_values=True)
    sampler._rng = gen()
    rows, t, window = draw_rules.draw_anchors(sampler, storage, index, B, min_history=3)
    assert ((t >= 3) & (t <= index.length[rows] - 2)).all() and window.shape == (B, 2)
    assert torch.equal(window, (index.start[rows] + t).unsqueeze(-1) + torch.arange(2))
    assert set(rows.tolist()) == set(range(5))


def test_positives_share_the_setting_or_fall_back_to_a_disjoint_own_segment():
    index = index_of()
    rows, t, start = anchors(index)
    pos_rows, ends = draw_rules.draw_positives(index, rows, start, t + 2, t, 3, gen())
    alone = rows == 2
    assert (pos_rows[~alone] != rows[~alone]).all()
    assert torch.equal(index.setting[pos_rows], index.setting[rows])
    assert (pos_rows[alone] == 2).all()  # setting 9: its own trajectory, sharing no step with
    own = ends[alone]  # the anchor's history and window [start, t + F)
    assert ((own <= start[alone]) | (own - 3 >= t[alone] + 2)).all()


def test_negatives_come_from_other_settings():
    index = index_of()
    rows, _, _ = anchors(index)
    neg_rows, ends = draw_rules.draw_negatives(index, rows, 4, 3, gen())
    assert neg_rows.shape == (B, 4) == ends.shape
    assert (index.setting[neg_rows] != index.setting[rows].unsqueeze(-1)).all()
    assert set(neg_rows[rows == 0].reshape(-1).tolist()) == {2, 3, 4}


def test_same_episode_history_shares_no_transition_with_the_anchors():
    index = index_of()
    rows, t, start = anchors(index)
    ends = draw_rules.draw_same_episode(index, rows, start, t, 3, gen())
    has_room = (start >= 1) | (index.length[rows] >= t + 3)
    disjoint = (ends <= start) | (ends - 3 >= t)
    assert disjoint[has_room].all() and (ends != t).all()


def test_other_episodes_are_other_trajectories_of_any_setting():
    index = index_of()
    rows, _, _ = anchors(index)
    other_rows, ends = draw_rules.draw_other_episodes(index, rows, 4, 3, gen())
    assert (other_rows != rows.unsqueeze(-1)).all()
    assert set(other_rows[rows == 0].reshape(-1).tolist()) == {1, 2, 3, 4}  # its own setting too
    length = index.length[other_rows]
    assert ((ends >= length.clamp(max=3)) & (ends <= length)).all()
