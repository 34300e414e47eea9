"""ContextBatchSampler: shapes, exact content (synthetic steps that encode (traj id, time)), the
contrastive rules, equality with HistoryStack's online histories on real rollouts, errors, seeding, cache.
"""

from __future__ import annotations

import re

import pytest
import torch
from synthetic_steps import K1, F, H, make_sampler, make_traj
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, GymEnv, TransformedEnv

from torchrl_domino import keys
from torchrl_domino.data import ContextBatchSampler, positive_other_episode
from torchrl_domino.transforms import ConfounderSampler, HistoryStack

OBS, ACT = 2, 1
D = 2 * OBS + ACT
# The default synthetic buffer: trajectory id -> (stored steps, setting id). Setting 2 has one trajectory.
TRAJS = {10: (20, 0), 11: (25, 0), 12: (18, 0), 13: (30, 1), 14: (22, 1), 15: (19, 2)}
HIST_KEYS = [keys.POSITIVE, keys.NEGATIVES, keys.SAME_EPISODE, keys.OTHER_EPISODES]


# ------------------------------------------------------------------ synthetic data


def make_buffer(trajs: dict[int, tuple[int, int]] = TRAJS, capacity: int = 1000, **kwargs):
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity))
    buffer.extend(torch.cat([make_traj(i, n, s, **kwargs) for i, (n, s) in trajs.items()]))
    return buffer


def decode(history: torch.Tensor, mask: torch.Tensor | None = None):
    """``[..., L, D]`` synthetic history -> (traj id, first time, end time) ``[...]``, checking that
    its valid slots are consecutive steps of one trajectory in the exact HistoryStack layout."""
    if mask is None:
        mask = torch.ones(history.shape[:-1], dtype=torch.bool)
    traj, time = history[..., 0], history[..., 1]
    valid_traj = torch.where(mask, traj, traj[..., -1:])
    assert (valid_traj == valid_traj[..., -1:]).all(), "slots from several trajectories"
    assert torch.equal(history[..., 2], torch.where(mask, 1000 * traj + time, 0))  # the action
    assert torch.equal(history[..., 3], torch.zeros_like(time))  # Δ traj id
    assert torch.equal(history[..., 4], mask.to(history.dtype))  # Δ time = 1 where valid
    assert torch.equal(history[~mask], torch.zeros_like(history[~mask]))
    assert mask[..., -1].all() and (mask.long().diff(dim=-1) >= 0).all()  # False only in front
    first = mask.long().argmax(-1, keepdim=True)
    first_time = time.gather(-1, first).squeeze(-1)
    steps = torch.arange(history.shape[-2], dtype=time.dtype)
    expected = first_time.unsqueeze(-1) + steps - first.squeeze(-1).unsqueeze(-1).to(time.dtype)
    assert torch.equal(torch.where(mask, time, 0), torch.where(mask, expected, 0)), "not consecutive"
    return traj[..., -1].long(), first_time.long(), time[..., -1].long() + 1


def tag(key: str) -> tuple[str, ...]:
    """Where a sub-batch keeps the trajectory ids of its segments."""
    return (key, *keys.TRAJ_IDS)


def setting_of(traj: torch.Tensor, trajs=TRAJS) -> torch.Tensor:
    return traj.clone().apply_(lambda i: trajs[i][1])


def length_of(traj: torch.Tensor, trajs=TRAJS) -> torch.Tensor:
    return traj.clone().apply_(lambda i: trajs[i][0])


# ------------------------------------------------------------------ shapes and exact content


def test_shapes_dtypes_and_device_of_every_key():
    batch = make_sampler(make_buffer(), batch_size=8).sample()
    f64, b = torch.float64, 8
    expected = {
        keys.HISTORY: ((b, H, D), f64),
        keys.HISTORY_MASK: ((b, H), torch.bool),
        keys.HISTORY_SLOTS: ((b, H), torch.int64),
        (keys.WINDOW, keys.OBSERVATION): ((b, F, OBS), f64),
        (keys.WINDOW, keys.ACTION): ((b, F, ACT), f64),  # stored float32, cast to the obs dtype
        (keys.WINDOW, keys.NEXT_OBSERVATION): ((b, F, OBS), f64),
        keys.SETTING_ID: ((b,), torch.int64),
        keys.TRAJ_IDS: ((b,), torch.int64),
        keys.CONFOUNDERS: ((b, 2), f64),
        "index": ((b,), torch.int64),
    }
    for key, batch_shape, length in [
        (keys.POSITIVE, (b,), H),
        (keys.NEGATIVES, (b, K1), H),
        (keys.SAME_EPISODE, (b,), H),
        (keys.OTHER_EPISODES, (b, K1), H),
    ]:
        expected[(key, keys.HISTORY)] = ((*batch_shape, length, D), f64)
        expected[(key, keys.HISTORY_MASK)] = ((*batch_shape, length), torch.bool)
        expected[(key, keys.HISTORY_SLOTS)] = ((*batch_shape, length), torch.int64)
        expected[(key, keys.SETTING_ID)] = (batch_shape, torch.int64)
        expected[tag(key)] = (batch_shape, torch.int64)
    got = {key: (tuple(v.shape), v.dtype) for key, v in batch.items(True, True)}
    assert got == expected
    assert batch.batch_size == (b,) and batch.device == torch.device("cpu")
    assert batch[keys.NEGATIVES].batch_size == (b, K1) and batch[keys.WINDOW].batch_size == (b, F)


def test_anchor_history_and_window_are_consecutive_steps_and_cover_every_valid_time():
    buffer = make_buffer()
    batch = make_sampler(buffer, batch_size=2000).sample()
    traj, first, t = decode(batch[keys.HISTORY])
    assert batch[keys.HISTORY_MASK].all()
    assert torch.equal(traj, batch[keys.TRAJ_IDS])
    assert torch.equal(first, t - H)
    window = batch[keys.WINDOW]
    steps = t.unsqueeze(-1) + torch.arange(F)
    assert torch.equal(window[keys.OBSERVATION][..., 0].long(), traj.unsqueeze(-1).expand(-1, F))
    assert torch.equal(window[keys.OBSERVATION][..., 1].long(), steps)  # s_t .. s_{t+F-1}
    assert torch.equal(window[keys.NEXT_OBSERVATION][..., 1].long(), steps + 1)
    assert torch.equal(window[keys.ACTION][..., 0].long(), 1000 * traj.unsqueeze(-1) + steps)
    # "index" is the storage index of step t
    assert torch.equal(buffer[:][keys.OBSERVATION][batch["index"]], window[keys.OBSERVATION][:, 0])
    assert torch.equal(batch[keys.SETTING_ID], setting_of(traj))
    assert torch.equal(batch[keys.CONFOUNDERS][:, 0].long(), batch[keys.SETTING_ID])
    # every anchor (trajectory, t) with t in [H, len - F] is drawn, and nothing else
    drawn = set(zip(traj.tolist(), t.tolist(), strict=True))
    assert drawn == {(i, s) for i, (n, _) in TRAJS.items() for s in range(H, n - F + 1)}


def test_contrastive_samples_follow_the_setting_and_episode_rules():
    batch = make_sampler(make_buffer(), batch_size=1000).sample()
    traj, _, t = decode(batch[keys.HISTORY])
    setting = batch[keys.SETTING_ID]
    alone = setting == 2  # traj 15 is the only trajectory of setting 2: documented fallback

    def sampled(key, rows=slice(None)):
        sub = batch[key][rows]
        src, first, end = decode(sub[keys.HISTORY], sub[keys.HISTORY_MASK])
        assert torch.equal(src, sub[keys.TRAJ_IDS])  # the tags say where the segment came from
        assert torch.equal(setting_of(src), sub[keys.SETTING_ID])
        assert ((end >= 1) & (end <= length_of(src))).all()
        return src, first, end

    def full_segments(src, first, end):
        assert (end - first == H).all()  # segment_len = H <= every length: full segments
        # both ends of the range are drawn: the segment from the first step, the one up to the last
        assert (end == H).any() and (end == length_of(src)).any()

    pos, pos_first, pos_end = sampled(keys.POSITIVE)
    assert torch.equal(setting_of(pos), setting)
    full_segments(pos[~alone], pos_first[~alone], pos_end[~alone])
    assert (pos[~alone] != traj[~alone]).all()
    # alone: its own episode, sharing no step with the anchor's history [t - H, t) or window [t, t + F)
    assert (pos[alone] == traj[alone]).all() and alone.any()
    before, after = pos_end[alone] <= t[alone] - H, pos_first[alone] >= t[alone] + F
    assert (before | after).all() and before.any() and after.any()
    assert (pos_end[alone][after] - pos_first[alone][after] == H).all()  # only full ones after
    # all other trajectories of the anchor's setting are used, e.g. both partners of traj 10
    assert set(pos[traj == 10].tolist()) == {11, 12}

    neg, neg_first, neg_end = sampled(keys.NEGATIVES)
    full_segments(neg, neg_first, neg_end)
    assert (setting_of(neg) != setting.unsqueeze(-1)).all()
    assert set(neg[setting == 0].unique().tolist()) == {13, 14, 15}

    # same episode (c_j+): another history of the anchor's episode, no transition in common
    same, same_first, same_end = sampled(keys.SAME_EPISODE)
    assert torch.equal(same, traj)
    before, after = same_end <= t - H, same_first >= t
    assert (before | after).all() and before.any() and after.any()
    assert (same_end == length_of(traj)).any()  # the history after the last step is a valid one

    other, other_first, other_end = sampled(keys.OTHER_EPISODES)
    full_segments(other, other_first, other_end)
    assert (other != traj.unsqueeze(-1)).all()
    assert (setting_of(other) == setting.unsqueeze(-1)).any()  # other episodes: any setting


def test_anchors_at_episode_starts_have_masked_histories_down_to_an_empty_one():
    """min_history=0 (the default): the encoder is trained on what the planner sees at t < H."""
    sampler = make_sampler(make_buffer(), batch_size=3000, min_history=0)
    batch = sampler.sample()
    valid = batch[keys.HISTORY_MASK].sum(-1)
    assert set(valid.tolist()) == set(range(H + 1))  # 0 .. H valid slots
    empty = valid == 0
    assert (batch[keys.HISTORY][empty] == 0).all()
    filled = ~empty
    _, first, t = decode(batch[keys.HISTORY][filled], batch[keys.HISTORY_MASK][filled])
    assert torch.equal(t - first, valid[filled])  # the history is everything since the start
    assert (first[valid[filled] < H] == 0).all()
    # the window starts at t: t = number of valid slots whenever the history is short
    window_t = batch[keys.WINDOW, keys.OBSERVATION][:, 0, 1].long()
    assert torch.equal(window_t[valid < H], valid[valid < H])
    assert sampler.min_trajectory_len == F
    with pytest.raises(ValueError, match=r"min_history=5 must be an int in \[0, history_len=4\]"):
        make_sampler(make_buffer(), min_history=H + 1)


def test_the_fraction_of_positives_from_another_episode_is_reported():
    batch = make_sampler(make_buffer(), batch_size=2000).sample()
    alone = (batch[keys.SETTING_ID] == 2).float().mean()  # setting 2 has one trajectory
    assert positive_other_episode(batch) == pytest.approx(1 - float(alone))
    assert positive_other_episode(make_sampler(make_buffer({1: (20, 0), 2: (20, 1)})).sample()) == 0.0


def test_segment_len_longer_than_some_trajectories_is_masked_in_front():
    long_segment = 22  # trajectories 10 (20), 12 (18), 15 (19) are shorter than that
    batch = make_sampler(make_buffer(), batch_size=400, segment_len=long_segment).sample()
    other_episode = batch[keys.POSITIVE, keys.TRAJ_IDS] != batch[keys.TRAJ_IDS]
    for key, rows in ((keys.POSITIVE, other_episode), (keys.NEGATIVES, slice(None))):
        sub = batch[key][rows]
        assert sub[keys.HISTORY].shape[-2:] == (long_segment, D)
        src, first, end = decode(sub[keys.HISTORY], sub[keys.HISTORY_MASK])
        n = length_of(src)
        valid = sub[keys.HISTORY_MASK].sum(-1)
        assert torch.equal(valid, n.clamp(max=long_segment))
        assert torch.equal(end[n < long_segment], n[n < long_segment])  # the whole trajectory
        assert (first[n < long_segment] == 0).all() and (n < long_segment).any()


# ------------------------------------------------------------------ real rollouts vs HistoryStack


def collect(settings=None, episodes: int = 8) -> TensorDictBase:
    sampler = ConfounderSampler(split="train", seed=0, settings=settings)
    env = TransformedEnv(
        GymEnv("domino_envs/Pendulum-m-l-v0", max_episode_steps=30), Compose(sampler, HistoryStack(10))
    )
    env.set_seed(0)
    collector = Collector(env, None, frames_per_batch=60, total_frames=30 * episodes)
    try:
        return torch.cat([batch.clone() for batch in collector])
    finally:
        collector.shutdown()


@pytest.fixture(scope="module")
def rollouts() -> dict[str, TensorDictBase]:
    cycled = [{"mass": 0.8, "length": 1.0}, {"mass": 1.2, "length": 0.9}, {"mass": 1.0, "length": 1.25}]
    return {"train": collect(), "cycled": collect(settings=cycled, episodes=6)}


def buffer_without_history(data: TensorDictBase):
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    history_keys = [keys.HISTORY, keys.HISTORY_MASK, ("next", keys.HISTORY), ("next", keys.HISTORY_MASK)]
    buffer.extend(data.reshape(-1).exclude(*history_keys))
    assert keys.HISTORY not in buffer[:].keys(True)
    return buffer


def test_real_rollout_histories_equal_history_stack_online(rollouts):
    data = rollouts["train"]
    assert data.shape == (240,) and data[keys.TRAJ_IDS].unique().numel() == 8
    sampler = ContextBatchSampler(
        buffer_without_history(data),
        history_len=10,
        future_len=5,
        num_negatives=6,
        batch_size=24,
        generator=torch.Generator().manual_seed(1),
    )
    batch = sampler.sample()
    index = batch["index"]
    # the anchor's history is HistoryStack's at step t; the window is the next F stored steps
    assert batch[keys.HISTORY].dtype == torch.float32
    assert torch.equal(batch[keys.HISTORY], data[keys.HISTORY][index])
    assert torch.equal(batch[keys.HISTORY_MASK], data[keys.HISTORY_MASK][index])  # episode starts too
    window = index.unsqueeze(-1) + torch.arange(5)
    assert (data[keys.TRAJ_IDS][window] == batch[keys.TRAJ_IDS].unsqueeze(-1)).all()
    assert torch.equal(batch[keys.WINDOW, keys.OBSERVATION], data[keys.OBSERVATION][window])
    assert torch.equal(batch[keys.WINDOW, keys.ACTION], data[keys.ACTION][window])
    assert torch.equal(batch[keys.WINDOW, keys.NEXT_OBSERVATION], data["next", keys.OBSERVATION][window])
    assert torch.equal(batch[keys.SETTING_ID], data[keys.SETTING_ID][index])
    assert torch.equal(batch[keys.CONFOUNDERS], data[keys.CONFOUNDERS][index])

    # every other history equals an online one (root or "next" of a step) of the trajectory it is tagged
    # with, masked in front where it is (an episode's first steps); none is empty
    online = torch.cat([data[keys.HISTORY], data["next", keys.HISTORY]])
    online_mask = torch.cat([data[keys.HISTORY_MASK], data["next", keys.HISTORY_MASK]])
    online_full = online_mask.any(-1)
    online_traj = data[keys.TRAJ_IDS].repeat(2)
    for key in HIST_KEYS:
        sub = batch[key].reshape(-1)
        match = (sub[keys.HISTORY][:, None] == online[None]).flatten(2).all(-1) & online_full
        assert match.any(-1).all(), key
        first_match = match.long().argmax(-1)
        assert torch.equal(online_traj[first_match], sub[keys.TRAJ_IDS]), key
    # 121 train settings, 8 episodes: here every setting has one trajectory, so positives fall back
    assert data[keys.SETTING_ID].unique().numel() == 8
    assert torch.equal(batch[tag(keys.POSITIVE)], batch[keys.TRAJ_IDS])
    assert (batch[keys.NEGATIVES, keys.SETTING_ID] != batch[keys.SETTING_ID].unsqueeze(-1)).all()


def test_real_rollout_positives_come_from_another_episode_of_the_same_setting(rollouts):
    data = rollouts["cycled"]
    assert data[keys.SETTING_ID].unique().numel() == 3  # 6 episodes, 2 per setting
    batch = ContextBatchSampler(
        buffer_without_history(data),
        num_negatives=4,
        batch_size=32,
        generator=torch.Generator().manual_seed(2),
    ).sample()
    anchor_traj, setting = batch[keys.TRAJ_IDS], batch[keys.SETTING_ID]
    traj_setting = {int(i): int(s) for i, s in zip(data[keys.TRAJ_IDS], data[keys.SETTING_ID], strict=True)}
    for key in HIST_KEYS:
        src = batch[tag(key)]
        assert torch.equal(batch[key, keys.SETTING_ID], src.clone().apply_(traj_setting.get)), key
    assert (batch[tag(keys.POSITIVE)] != anchor_traj).all()
    assert torch.equal(batch[keys.POSITIVE, keys.SETTING_ID], setting)
    assert (batch[keys.NEGATIVES, keys.SETTING_ID] != setting.unsqueeze(-1)).all()
    assert torch.equal(batch[tag(keys.SAME_EPISODE)], anchor_traj)
    assert (batch[tag(keys.OTHER_EPISODES)] != anchor_traj.unsqueeze(-1)).all()


# ------------------------------------------------------------------ errors


@pytest.mark.parametrize(
    ("name", "bad"),
    [
        ("history_len", 0),
        ("future_len", -1),
        ("segment_len", 0),
        ("num_negatives", 0),
        ("batch_size", 0),
        ("history_len", True),
        ("batch_size", 2.5),
    ],
)
def test_bad_constructor_values_raise(name, bad):
    with pytest.raises(ValueError, match=f"^{name}={re.escape(repr(bad))} must be a positive int$"):
        ContextBatchSampler(make_buffer(), **{name: bad})


def assert_raises_before_any_draw(sampler: ContextBatchSampler, error, match: str) -> None:
    state = sampler.generator.get_state()
    with pytest.raises(error, match=match):
        sampler.sample()
    assert torch.equal(sampler.generator.get_state(), state)


def test_empty_buffer_and_single_setting_raise():
    empty = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    assert_raises_before_any_draw(make_sampler(empty), ValueError, "replay buffer is empty")
    one_setting = make_buffer({1: (20, 4), 2: (20, 4)})
    match = r"single 'setting_id' \(4, in 2 usable trajectories\).*at least two distinct settings"
    assert_raises_before_any_draw(make_sampler(one_setting), ValueError, match)


def test_a_non_contrastive_sampler_needs_one_setting_and_draws_only_the_anchor():
    """Presets without InfoNCE (T-MCL, CaDM, none) read history and window only: one setting is enough."""
    one_setting = make_buffer({1: (20, 4), 2: (20, 4)})
    batch = make_sampler(one_setting, contrastive=False).sample()
    assert set(batch.keys()) == {
        keys.HISTORY,
        keys.HISTORY_MASK,
        keys.HISTORY_SLOTS,
        keys.WINDOW,
        keys.SETTING_ID,
        "collector",
        keys.CONFOUNDERS,
        "index",
    }
    assert not any(key in batch for key in HIST_KEYS)
    traj, _, end = decode(batch[keys.HISTORY], batch[keys.HISTORY_MASK])
    assert torch.equal(end, batch[keys.WINDOW, keys.OBSERVATION][:, 0, 1].long())  # window follows it
    assert torch.equal(traj, batch[keys.WINDOW, keys.OBSERVATION][:, 0, 0].long())
    # The anchors are the contrastive sampler's anchors: the same seed draws the same ones.
    full = make_sampler(make_buffer(), contrastive=True).sample()
    anchor_only = make_sampler(make_buffer(), contrastive=False).sample()
    for key in (keys.HISTORY, keys.HISTORY_MASK, "index"):
        assert torch.equal(full[key], anchor_only[key]), key
    assert (full[keys.WINDOW] == anchor_only[keys.WINDOW]).all()


def test_short_trajectory_raises_naming_it_or_is_skipped_as_an_anchor():
    trajs = {**TRAJS, 16: (H + F - 1, 1)}
    match = rf"trajectory \('collector', 'traj_ids'\)=16 has {H + F - 1} stored steps, .* = {H + F}"
    assert_raises_before_any_draw(make_sampler(make_buffer(trajs)), ValueError, match)

    batch = make_sampler(make_buffer(trajs), batch_size=500, drop_short_trajectories=True).sample()
    assert 16 not in batch[keys.TRAJ_IDS].tolist()  # never an anchor...
    seen = torch.cat([batch[keys.TRAJ_IDS]] + [batch[tag(key)].reshape(-1) for key in HIST_KEYS])
    assert set(seen.tolist()) == {*TRAJS, 16}  # ...but a positive, negative or other episode
    for key in HIST_KEYS:  # its segments are its own steps, masked in front (checked by decode)
        hist, mask = batch[key, keys.HISTORY], batch[key, keys.HISTORY_MASK]
        traj, first, end = decode(hist, mask)
        from16 = traj == 16
        assert (first[from16] >= 0).all() and (end[from16] <= H + F - 1).all()

    all_short = make_sampler(make_buffer({1: (5, 0), 2: (6, 1)}), drop_short_trajectories=True)
    assert_raises_before_any_draw(all_short, ValueError, r"all 2 trajectories are shorter .* = 7")
    # a setting whose only episode fell over early still gives the negatives of the other's anchors
    one_long = make_sampler(make_buffer({1: (20, 0), 2: (3, 1)}), drop_short_trajectories=True).sample()
    assert set(one_long[keys.NEGATIVES, keys.TRAJ_IDS].unique().tolist()) == {2}
    assert (one_long[keys.NEGATIVES, keys.HISTORY_MASK].sum(-1) <= 3).all()


def test_missing_key_lists_the_stored_keys():
    sampler = make_sampler(make_buffer(), observation_key="pixels")
    match = r"key 'pixels' is not in the replay buffer; stored keys: \[.*'observation'.*\]"
    assert_raises_before_any_draw(sampler, ValueError, match)
    no_traj_ids = make_buffer(traj_key="episode")
    assert_raises_before_any_draw(make_sampler(no_traj_ids), KeyError, r"\('collector', 'traj_ids'\)")


def test_traj_ids_with_a_trailing_dim_raise():
    data = torch.cat([make_traj(1, 20, 0), make_traj(2, 20, 1)])
    data[keys.TRAJ_IDS] = data[keys.TRAJ_IDS].unsqueeze(-1)  # as TrajCounter writes them
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    buffer.extend(data)
    match = r"\('collector', 'traj_ids'\) must hold one value per step, shape \[40\], got \[40, 1\]"
    assert_raises_before_any_draw(make_sampler(buffer), ValueError, match)


def test_setting_change_inside_a_trajectory_raises():
    data = torch.cat([make_traj(1, 20, 0), make_traj(2, 20, 1)])
    data[keys.SETTING_ID][25] = 3
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    buffer.extend(data)
    match = r"changes inside trajectory \('collector', 'traj_ids'\)=2 \(from 1 to 3 at storage index 25\)"
    assert_raises_before_any_draw(make_sampler(buffer), ValueError, match)


# ------------------------------------------------------------------ seeding, cache, storage layouts


def test_same_seed_same_batch_other_seed_other_batch():
    buffer = make_buffer()
    first, again = make_sampler(buffer, seed=3).sample(), make_sampler(buffer, seed=3).sample()
    assert (first == again).all()
    assert not (first == make_sampler(buffer, seed=4).sample()).all()
    sampler = make_sampler(buffer, seed=3)
    sampler.sample()
    assert not (sampler.sample() == first).all()  # the stream moves on


def test_cache_is_kept_until_extend_and_rebuilt_after():
    buffer = make_buffer()
    sampler = make_sampler(buffer, batch_size=300)
    sampler.sample()
    table = sampler._table
    sampler.sample()
    assert sampler._table is table  # nothing written: no rebuild
    buffer.extend(make_traj(20, 15, 3))
    batch = sampler.sample()
    assert sampler._table is not table
    assert 20 in batch[keys.TRAJ_IDS].tolist() and 3 in batch[keys.SETTING_ID].tolist()


def test_full_circular_buffer_wrap_and_overwrite():
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(50))
    for traj_id, setting in [(0, 0), (1, 1), (2, 0)]:  # 60 steps into 50 slots: traj 2 wraps
        buffer.extend(make_traj(traj_id, 20, setting))
    sampler = make_sampler(buffer, batch_size=500)
    batch = sampler.sample()
    traj, first, _ = decode(batch[keys.HISTORY])
    # traj 0 lost its first 10 steps to traj 2's tail; traj 2 spans storage 40..49 then 0..9
    assert first[traj == 0].min() == 10
    assert ((traj == 2) & (first < 10) & (first + H > 10)).any()  # a history across the wrap point
    for key in HIST_KEYS:
        decode(batch[key, keys.HISTORY], batch[key, keys.HISTORY_MASK])

    # the length stays 50, but the write count changes: the table is rebuilt
    buffer.extend(make_traj(3, 10, 1))  # overwrites what was left of traj 0
    batch = sampler.sample()
    seen = torch.cat([batch[keys.TRAJ_IDS]] + [batch[tag(key)].reshape(-1) for key in HIST_KEYS])
    assert set(seen.tolist()) == {1, 2, 3}


def test_user_keys():
    names = {"observation_key": "state", "action_key": "act", "setting_key": "task"}
    buffer = make_buffer(traj_key="episode", **names)
    batch = make_sampler(buffer, traj_key="episode", **names).sample()
    traj, _, _ = decode(batch[keys.HISTORY])
    assert torch.equal(traj, batch["episode"])
    assert torch.equal(batch["task"], setting_of(traj))
    assert torch.equal(batch[keys.WINDOW, keys.OBSERVATION][:, 0, 0].long(), traj)
    assert (batch[keys.NEGATIVES, "task"] != batch["task"].unsqueeze(-1)).all()
