"""HistoryStack (online) and rebuild_history (offline): content, resets, specs, batched envs."""

from __future__ import annotations

import re
from functools import partial

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import (
    Compose,
    DoubleToFloat,
    GymEnv,
    InitTracker,
    ParallelEnv,
    SerialEnv,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_domino.keys import HISTORY, HISTORY_MASK, TRAJ_IDS
from torchrl_domino.transforms import HistoryStack, rebuild_history

H = 4
LIMIT = 7  # short episodes, so a 30-step rollout crosses several resets
OBS, ACT = 3, 1  # Pendulum
D = OBS + ACT + OBS


def make_pendulum(max_episode_steps: int = LIMIT) -> GymEnv:
    """Module-level factory: ParallelEnv workers must be able to pickle it."""
    return GymEnv("Pendulum-v1", max_episode_steps=max_episode_steps)


def make_pendulum_with_history() -> TransformedEnv:
    return TransformedEnv(make_pendulum(5), HistoryStack(history_len=3))


def rollout(env, steps: int = 30, seed: int = 0):
    env.set_seed(seed)
    return env.rollout(steps, break_when_any_done=False)


def assert_matches_offline(td, history_len: int = H, **kwargs) -> None:
    history, mask = rebuild_history(td, history_len, **kwargs)
    assert history.dtype == td[HISTORY].dtype
    assert torch.equal(history, td[HISTORY])
    assert torch.equal(mask, td[HISTORY_MASK])


# ------------------------------------------------------------------ arguments and specs


@pytest.mark.parametrize("bad", [0, -3, 2.5, "10", None, True])
def test_bad_history_len_raises(bad):
    with pytest.raises(ValueError, match=f"history_len.*{re.escape(repr(bad))}"):
        HistoryStack(history_len=bad)
    td = TensorDict(batch_size=[3])
    with pytest.raises(ValueError, match="history_len"):
        rebuild_history(td, bad)


@pytest.mark.parametrize(
    ("kwargs", "missing"), [({"observation_key": "pixels"}, "pixels"), ({"action_key": "u"}, "u")]
)
def test_missing_key_is_named(kwargs, missing):
    with pytest.raises(KeyError, match=f"'{missing}' not in the"):
        env = TransformedEnv(make_pendulum(), HistoryStack(H, **kwargs))
        env.observation_spec  # noqa: B018  (specs may be built lazily)


def test_specs_shapes_dtypes_and_check_env_specs():
    env = TransformedEnv(make_pendulum(), HistoryStack(H))
    check_env_specs(env)
    assert env.observation_spec[HISTORY].shape == (H, D)
    assert env.observation_spec[HISTORY].dtype == torch.float32
    assert env.observation_spec[HISTORY_MASK].shape == (H,)
    assert env.observation_spec[HISTORY_MASK].dtype == torch.bool
    # also a state, so batched envs forward it to workers that hold the transform
    assert HISTORY in env.state_spec.keys(True)

    batched = TransformedEnv(SerialEnv(2, make_pendulum), HistoryStack(H))
    check_env_specs(batched)
    assert batched.observation_spec[HISTORY].shape == (2, H, D)
    assert batched.observation_spec[HISTORY_MASK].shape == (2, H)


def test_mujoco_dtype_follows_observation():
    raw = TransformedEnv(GymEnv("HalfCheetah-v5"), HistoryStack())
    check_env_specs(raw)
    assert raw.observation_spec[HISTORY].shape == (10, 17 + 6 + 17)
    assert raw.observation_spec[HISTORY].dtype == torch.float64  # MuJoCo obs are float64
    # after DoubleToFloat in the same Compose, the history is float32 (spec and data)
    cast = TransformedEnv(GymEnv("HalfCheetah-v5"), Compose(DoubleToFloat(), HistoryStack()))
    check_env_specs(cast)
    td = cast.rollout(3)
    assert td[HISTORY].dtype == torch.float32
    assert cast.observation_spec[HISTORY].dtype == torch.float32


# ------------------------------------------------------------------ content


def test_content_last_slot_mask_counts_and_reset():
    env = TransformedEnv(make_pendulum(), HistoryStack(H))
    td = rollout(env)
    obs, act, hist, mask = td["observation"], td["action"], td[HISTORY], td[HISTORY_MASK]
    done = td["next", "done"].squeeze(-1)
    assert done.sum() >= 3  # several episodes in the rollout

    # steps since the last reset, computed by hand
    since_reset = []
    count = 0
    for t in range(len(td)):
        since_reset.append(count)
        count = 0 if done[t] else count + 1
    since_reset = torch.tensor(since_reset)
    assert since_reset.max() == LIMIT - 1
    assert torch.equal(mask.sum(-1), since_reset.clamp(max=H))
    # valid slots are the newest ones
    assert torch.equal(mask, torch.arange(H) >= H - since_reset.clamp(max=H)[:, None])

    for t in range(1, len(td)):
        if since_reset[t] == 0:
            # reset clears: zeros and all False (also at t = 0)
            assert not mask[t].any()
            assert torch.count_nonzero(hist[t]) == 0
            continue
        expected = torch.cat([obs[t - 1], act[t - 1], obs[t] - obs[t - 1]])
        torch.testing.assert_close(hist[t, -1], expected, rtol=0, atol=0)
        # shift: older slots are the previous history moved by one
        assert torch.equal(hist[t, :-1], hist[t - 1, 1:])
    assert not mask[0].any() and torch.count_nonzero(hist[0]) == 0
    # invalid slots are zeros
    assert torch.count_nonzero(hist[~mask]) == 0
    # the "next" entry is the history of t + 1 within an episode
    nxt = ~done
    assert torch.equal(td["next", HISTORY][:-1][nxt[:-1]], hist[1:][nxt[:-1]])


def test_discrete_action_counts_as_one_feature():
    env = TransformedEnv(GymEnv("CartPole-v1"), HistoryStack(H))  # one-hot action, 2 values
    check_env_specs(env)
    td = rollout(env, steps=6)
    assert td[HISTORY].shape == (6, H, 4 + 2 + 4)
    assert_matches_offline(td)


# ------------------------------------------------------------------ online == offline


@pytest.mark.parametrize("signal", ["done", "is_init", "traj_ids"])
def test_online_equals_offline_rollout(signal):
    transform = Compose(InitTracker(), HistoryStack(H)) if signal == "is_init" else HistoryStack(H)
    env = TransformedEnv(make_pendulum(), transform)
    td = rollout(env)
    if signal == "traj_ids":
        ids = torch.cumsum(td["next", "done"].squeeze(-1).long(), 0)
        td[TRAJ_IDS] = torch.cat([ids.new_zeros(1), ids[:-1]])
    only = {"done": ("next", "done"), "is_init": "is_init", "traj_ids": TRAJ_IDS}[signal]
    # keep only the episode signal under test
    drop = [k for k in (("next", "done"), "is_init", TRAJ_IDS) if k != only]
    assert_matches_offline(td.exclude(*drop))
    # without any boundary signal, the rollout reads as one episode: must differ
    with pytest.raises(AssertionError):
        assert_matches_offline(td.exclude(("next", "done"), "is_init", TRAJ_IDS))


def test_online_equals_offline_partial_resets_on_top_of_serial_env():
    # env 0 resets every 3 steps, env 1 never within the rollout: partial resets
    env = TransformedEnv(
        SerialEnv(2, [partial(make_pendulum, 3), partial(make_pendulum, 100)]), HistoryStack(H)
    )
    td = rollout(env, steps=12)
    assert td.shape == (2, 12)
    counts = td[HISTORY_MASK].sum(-1)
    assert torch.equal(counts[0], torch.tensor([0, 1, 2] * 4))
    # env 1 keeps its history through env 0's resets
    assert torch.equal(counts[1], torch.arange(12).clamp(max=H))
    assert torch.equal(td[HISTORY][1, 4:, :-1], td[HISTORY][1, 3:-1, 1:])
    assert_matches_offline(td)


def test_partial_reset_call_keeps_other_env_history():
    env = TransformedEnv(SerialEnv(2, make_pendulum), HistoryStack(H))
    env.set_seed(0)
    td = env.reset()
    for _ in range(3):
        td = step_mdp(env.rand_step(td))
    before, mask_before = td[HISTORY].clone(), td[HISTORY_MASK].clone()
    assert mask_before.sum(-1).tolist() == [3, 3]
    td["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(td)  # note: updates td in place too
    assert out[HISTORY_MASK].sum(-1).tolist() == [0, 3]
    assert torch.count_nonzero(out[HISTORY][0]) == 0
    assert torch.equal(out[HISTORY][1], before[1])
    # the transform's own reset (also used on native auto-reset) honours "_reset" by itself,
    # not only through EnvBase._update_during_reset
    reset_in = TensorDict(
        {"_reset": torch.tensor([[False], [True]]), HISTORY: before, HISTORY_MASK: mask_before},
        batch_size=[2],
    )
    own = env.transform._reset(reset_in, TensorDict(batch_size=[2]))
    assert torch.equal(own[HISTORY][0], before[0])
    assert own[HISTORY_MASK].sum(-1).tolist() == [3, 0]
    assert torch.count_nonzero(own[HISTORY][1]) == 0


def test_online_equals_offline_collector_and_flat_buffer():
    env = TransformedEnv(SerialEnv(2, make_pendulum), HistoryStack(H))
    collector = Collector(env, None, frames_per_batch=20, total_frames=60)
    try:
        batches = [batch.clone() for batch in collector]
    finally:
        collector.shutdown()
    data = torch.cat(batches, dim=-1)  # [2 envs, 30 steps]: trajectories cross batch borders
    assert data.shape == (2, 30)
    assert data[TRAJ_IDS].unique().numel() >= 8
    # traj ids alone are enough to find the episodes
    assert_matches_offline(data.exclude(("next", "done"), "is_init"))

    # replay-buffer shape: flat [N] storage, each trajectory contiguous, history not stored
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    flat = data.reshape(-1)
    buffer.extend(flat.exclude(HISTORY, HISTORY_MASK, ("next", HISTORY), ("next", HISTORY_MASK)))
    stored = buffer[:]
    assert HISTORY not in stored.keys(True)
    history, mask = rebuild_history(stored.exclude(("next", "done")), H)
    assert torch.equal(history, flat[HISTORY])
    assert torch.equal(mask, flat[HISTORY_MASK])


def test_inside_parallel_env_workers():
    env = ParallelEnv(2, make_pendulum_with_history)
    try:
        check_env_specs(env)
        td = rollout(env, steps=12)
        assert td[HISTORY_MASK].sum(-1)[0].tolist() == [0, 1, 2, 3, 3] * 2 + [0, 1]
        assert_matches_offline(td, history_len=3)
        assert not torch.equal(td[HISTORY][0], td[HISTORY][1])  # workers differ (seeded apart)
    finally:
        env.close()


def test_cpu_numpy_path_equals_torch_path():
    """The CPU fast path and the device-agnostic torch path append identical transitions."""
    env = TransformedEnv(GymEnv("HalfCheetah-v5"), HistoryStack(history_len=3))  # f64 obs, f32 act
    transform = env.transform
    td = env.reset()
    for _ in range(5):
        td["action"] = env.action_spec.rand()
        stepped = env.step(td.clone())
        args = [td[HISTORY], td[HISTORY_MASK], td["observation"], td["action"]]
        args.append(stepped["next", "observation"])
        via_torch = transform._append_transition_torch(*args)
        assert torch.equal(via_torch[0], stepped["next", HISTORY])
        assert torch.equal(via_torch[1], stepped["next", HISTORY_MASK])
        td = step_mdp(stepped)
    assert td[HISTORY_MASK].all()
