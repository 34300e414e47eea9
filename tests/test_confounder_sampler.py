"""ConfounderSampler: settings per episode, keys and specs, splits, seeding, batched envs."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from torchrl.envs import GymEnv, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.transforms import ConfounderSampler, draw_schedule, schedule_settings, switch_split

PENDULUM = "domino_envs/Pendulum-m-l-v0"
N_TRAIN = 11 * 11  # Pendulum: 11 masses x 11 lengths
N_TEST = 4 * 4


def make_env(env_id: str = PENDULUM, **sampler_kwargs) -> TransformedEnv:
    return TransformedEnv(GymEnv(env_id), ConfounderSampler(**sampler_kwargs))


def make_pendulum() -> TransformedEnv:
    """Module-level factory: ParallelEnv workers must be able to pickle it."""
    return make_env()


def make_sharded_pendulum(settings_shard: tuple[int, int]) -> TransformedEnv:
    return make_env(settings_shard=settings_shard)


def reset_ids(env, resets: int) -> list[int]:
    return [int(env.reset()["setting_id"]) for _ in range(resets)]


@pytest.mark.parametrize("env_id", ["domino_envs/Pendulum-m-l-v0", "domino_envs/CrippledAnt-m-d-v0"])
def test_specs_and_keys_on_every_step(env_id):
    env = make_env(env_id)
    check_env_specs(env)
    env.set_seed(0)
    rollout = env.rollout(6, break_when_any_done=False)
    space = env.transform.confounder_space
    assert rollout["confounders"].shape == (6, len(space))
    assert rollout["confounders"].dtype == torch.float32
    assert rollout["setting_id"].dtype == torch.int64
    assert torch.equal(rollout["next", "setting_id"], rollout["setting_id"])
    applied = env.transform.gym_env.confounders
    assert rollout["confounders"][0].tolist() == pytest.approx(space.as_vector(applied))
    assert int(rollout["setting_id"][0]) == space.setting_id(applied)


def test_random_train_settings_by_default():
    env = make_env(seed=3)
    unwrapped = env.transform.gym_env
    train = env.transform.confounder_space.train
    ids = set()
    for _ in range(30):
        td = env.reset()
        ids.add(int(td["setting_id"]))
        setting = unwrapped.confounders
        assert all(setting[name] in train[name] for name in train)
    assert max(ids) < N_TRAIN
    assert len(ids) > 10  # random, not fixed


def test_fixed_setting_and_cycle():
    fixed = make_env(settings={"mass": 1.5, "length": 0.5})
    # mass 1.5 is the 4th test mass (index 3), length 0.5 the 1st test length: 3 * 4 + 0.
    assert reset_ids(fixed, 3) == [N_TRAIN + 12] * 3

    cycle = [{"mass": 0.5, "length": 0.5}, {"mass": 3.0}, {"mass": 0.75, "length": 0.75}]
    env = make_env(settings=cycle)
    seen = []
    for _ in range(6):
        env.reset()
        seen.append(env.transform.gym_env.confounders)
    assert [s["mass"] for s in seen] == [0.5, 3.0, 0.75] * 2
    assert seen[1]["length"] == 1.0  # a partial setting is completed from the nominal one


def test_set_split_switches_without_rebuilding():
    env = make_env(seed=0)
    assert max(reset_ids(env, 10)) < N_TRAIN
    sampler = env.transform
    sampler.set_split("test")
    test_ids = reset_ids(env, 10)
    assert all(N_TRAIN <= i < N_TRAIN + N_TEST for i in test_ids)
    switch_split(env, "train")
    assert max(reset_ids(env, 10)) < N_TRAIN


def test_same_seed_repeats_and_different_seeds_differ():
    env = make_env()
    sequences = []
    for seed in (0, 0, 1):
        env.set_seed(seed)
        sequences.append(reset_ids(env, 8))
    assert sequences[0] == sequences[1]
    assert sequences[0] != sequences[2]
    # The constructor seed alone fixes the stream of an env that is never seeded.
    assert reset_ids(make_env(seed=7), 8) == reset_ids(make_env(seed=7), 8)


def test_serial_env_workers_differ_and_switch_split():
    env = SerialEnv(2, make_pendulum)
    env.set_seed(0)
    ids = torch.stack([env.reset()["setting_id"] for _ in range(6)])
    assert not torch.equal(ids[:, 0], ids[:, 1])
    switch_split(env, "test")
    assert (env.reset()["setting_id"] >= N_TRAIN).all()
    env.close()


def test_parallel_env_seeding_split_and_partial_reset():
    env = ParallelEnv(2, make_pendulum)
    try:
        runs = []
        for _ in range(2):
            env.set_seed(0)
            runs.append(torch.stack([env.reset()["setting_id"] for _ in range(6)]))
        assert torch.equal(runs[0], runs[1])  # the same seed repeats
        assert not torch.equal(runs[0][:, 0], runs[0][:, 1])  # workers draw different sequences

        switch_split(env, "test")
        td = env.reset()
        assert (td["setting_id"] >= N_TRAIN).all()

        # Partial reset: only worker 1 resets; worker 0 keeps its episode and its setting.
        before = td["setting_id"].clone()
        changed = False
        for _ in range(8):
            td = td.clone().set("_reset", torch.tensor([[False], [True]]))
            td = env.reset(td)
            assert td["setting_id"][0] == before[0]
            changed |= bool(td["setting_id"][1] != before[1])
        assert changed
        rollout = env.rollout(3)
        assert rollout["confounders"].shape == (2, 3, 2)
    finally:
        env.close()


def test_setting_id_is_stable_across_processes():
    env = make_env(settings={"mass": 0.8, "length": 1.2})
    local = int(env.reset()["setting_id"])
    code = (
        "import gymnasium as gym, domino_envs;"
        "u = gym.make('domino_envs/Pendulum-m-l-v0').unwrapped;"
        "print(u.confounder_space.setting_id({'mass': 0.8, 'length': 1.2}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(out.stdout.strip()) == local


def test_clear_errors():
    with pytest.raises(ValueError, match=r"split='val'.*'train', 'test'"):
        ConfounderSampler(split="val")
    with pytest.raises(ValueError, match=r"split='val'"):
        ConfounderSampler().set_split("val")
    with pytest.raises(ValueError, match=r"unknown confounder 'gravity'"):
        make_env(settings={"gravity": 2.0})
    with pytest.raises(ValueError, match=r"mass=-1.0"):
        make_env(settings={"mass": -1.0})
    with pytest.raises(ValueError, match=r"needs a domino_envs environment"):
        TransformedEnv(GymEnv("Pendulum-v1"), ConfounderSampler())
    with pytest.raises(ValueError, match=r"no ConfounderSampler"):
        switch_split(GymEnv(PENDULUM), "test")


def test_draw_schedule_takes_settings_without_replacement():
    space = make_env().transform.confounder_space
    rng = np.random.default_rng(0)
    ids = [space.setting_id(s) for s in draw_schedule(space, "train", N_TRAIN, generator=rng)]
    assert sorted(ids) == list(range(N_TRAIN))  # every train setting once before any repeats
    longer = draw_schedule(space, "test", N_TEST + 3, generator=rng)
    assert len({space.setting_id(s) for s in longer}) == N_TEST
    paired = [space.setting_id(s) for s in draw_schedule(space, "train", 6, 2, generator=rng)]
    assert paired[0::2] == paired[1::2] and len(set(paired)) == 3  # two episodes per setting, in a row
    again = draw_schedule(space, "train", 6, 2, generator=np.random.default_rng(5))
    assert again == draw_schedule(space, "train", 6, 2, generator=np.random.default_rng(5))
    with pytest.raises(ValueError, match=r"^episodes_per_setting=0 must be a positive int$"):
        draw_schedule(space, "train", 4, 0)


def test_a_schedule_gives_each_parallel_worker_its_own_settings():
    """The smoke-budget crash: two workers drawing the same setting left InfoNCE without negatives."""
    env = ParallelEnv(
        2, make_sharded_pendulum, create_env_kwargs=[{"settings_shard": (i, 2)} for i in range(2)]
    )
    try:
        space = make_env().transform.confounder_space
        schedule = draw_schedule(space, "train", 4, generator=np.random.default_rng(0))
        expected = torch.tensor([space.setting_id(s) for s in schedule]).reshape(2, 2)  # [episode, worker]
        for seed in (0, 8):  # whatever the env seed
            env.set_seed(seed)
            schedule_settings(env, schedule)
            ids = torch.stack([env.reset()["setting_id"] for _ in range(4)])
            assert torch.equal(ids[:2], expected) and torch.equal(ids[2:], expected)  # cycled
    finally:
        env.close()
    with pytest.raises(ValueError, match=r"settings_shard=\(2, 2\) must be \(index, count\)"):
        ConfounderSampler(settings_shard=(2, 2))


def test_public_accessors_reach_the_env_functions():
    env = make_env()
    sampler = env.transform
    gym_env = env.base_env.unwrapped  # GymEnv forwards attributes to the gymnasium env
    assert sampler.gym_env is gym_env
    assert sampler.reward_fn == gym_env.reward_fn and sampler.done_fn == gym_env.done_fn
    assert sampler.confounder_space is gym_env.confounder_space
