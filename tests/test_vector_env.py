"""The vector env (issue 27): N copies in one SyncVectorEnv give, copy by copy, what N separate envs give.

Same seeds (copy ``i`` of a vector seeded ``s`` is a separate env seeded ``s + i``), same actions and
the same resets, one copy at a time: observations, rewards, confounders, setting ids and histories are
equal bit for bit, across partial resets. Then the batched evaluation against evaluating the settings
one by one.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import check_env_specs, step_mdp

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino import keys
from torchrl_domino.training.envs import DominoEnvFactory, make_env, make_vector_env
from torchrl_domino.transforms import schedule_settings, switch_split

PENDULUM = "domino_envs/Pendulum-m-l-v0"
CHEETAH = "domino_envs/HalfCheetah-m-d-v0"
COMPARED = (
    keys.OBSERVATION,
    keys.CONFOUNDERS,
    keys.SETTING_ID,
    keys.HISTORY,
    keys.HISTORY_MASK,
    ("next", keys.OBSERVATION),
    ("next", "reward"),
    ("next", keys.HISTORY),
    ("next", keys.HISTORY_MASK),
)


def drive(env, actions: torch.Tensor, resets: np.ndarray) -> TensorDictBase:
    """Steps ``env`` with ``actions[t]`` and, after step t, resets the copies where ``resets[t]``
    (all of an unbatched env's, or a vector's named copies, through ``"_reset"``): ``[*batch, T]``."""
    td = env.reset()
    steps = []
    for t in range(actions.shape[0]):
        td.set(keys.ACTION, actions[t].reshape(env.action_spec.shape))
        td = env.step(td)
        steps.append(td.clone())
        td = step_mdp(td)
        if resets[t].any():
            if env.batch_size:
                td.set("_reset", torch.as_tensor(resets[t]).reshape(*env.batch_size, 1))
                td = env.reset(td)
            else:
                td = env.reset()
    return torch.stack(steps, dim=len(env.batch_size))


def assert_copies_match(vector_rollout: TensorDictBase, separate: list[TensorDictBase]) -> None:
    for i, single in enumerate(separate):
        for key in COMPARED:
            assert torch.equal(vector_rollout[i][key], single[key]), (i, key)


@pytest.mark.parametrize("env_id", [PENDULUM, CHEETAH])
def test_copies_equal_separate_envs_across_partial_resets(env_id):
    num_envs, steps, history_len, seed = 3, 16, 4, 11
    vector = make_vector_env(env_id, episode_len=100, history_len=history_len, num_envs=num_envs)
    separate = [make_env(env_id, episode_len=100, history_len=history_len) for _ in range(num_envs)]
    act_dim = vector.action_spec.shape[-1]
    actions = torch.rand(steps, num_envs, act_dim, generator=torch.Generator().manual_seed(0)) * 2 - 1
    # copy 1 restarts after steps 4 and 9, copy 2 after step 6, copy 0 never: the other rows keep
    # their histories and settings through each partial reset
    resets = np.zeros((steps, num_envs), dtype=bool)
    resets[4, 1] = resets[9, 1] = resets[6, 2] = True
    vector.set_seed(seed)
    for i, env in enumerate(separate):
        env.set_seed(seed + i)
    vector_rollout = drive(vector, actions, resets)
    separate_rollouts = [drive(env, actions[:, i], resets[:, i]) for i, env in enumerate(separate)]
    assert_copies_match(vector_rollout, separate_rollouts)
    # each restart drew a new setting for that copy alone, and cleared only its history
    ids = vector_rollout[keys.SETTING_ID]
    assert len(set(ids[1].tolist())) == 3 and len(set(ids[0].tolist())) == 1
    assert vector_rollout[keys.HISTORY_MASK][1, 5].sum() == 0
    assert vector_rollout[keys.HISTORY_MASK][0, 5].sum() == history_len


def test_truncation_resets_through_rollout_as_separate_envs_do():
    """``rollout`` resets the copies that are done by itself (step_and_maybe_reset)."""
    vector = make_vector_env(PENDULUM, episode_len=5, history_len=3, num_envs=2)
    separate = [make_env(PENDULUM, episode_len=5, history_len=3) for _ in range(2)]
    actions = torch.linspace(-2, 2, 24).reshape(12, 2, 1)
    vector.set_seed(3)
    for i, env in enumerate(separate):
        env.set_seed(3 + i)

    def replay(table):
        step = iter(range(len(table)))
        return lambda td: td.set(keys.ACTION, table[next(step)].reshape(*td.batch_size, 1))

    vector_rollout = vector.rollout(12, replay(actions), break_when_any_done=False)
    separate_rollouts = [
        env.rollout(12, replay(actions[:, i]), break_when_any_done=False) for i, env in enumerate(separate)
    ]
    assert_copies_match(vector_rollout, separate_rollouts)
    assert vector_rollout["next", "truncated"].sum() == 2 * 2  # two 5-step episodes per copy


def test_fixed_settings_one_per_copy_and_schedules_spread_over_copies():
    factory = DominoEnvFactory(PENDULUM, episode_len=3, history_len=2)
    space = factory.info().confounder_space
    settings = space.settings("test")[:3]
    env = factory.evaluation_env(settings)
    check_env_specs(env)
    env.set_seed(0)
    rollout = env.rollout(9, break_when_any_done=False)  # three episodes per copy
    expected = torch.tensor([space.setting_id(s) for s in settings])
    assert torch.equal(rollout[keys.SETTING_ID], expected[:, None].expand(3, 9))

    collection = factory.collection_env()  # two copies
    schedule = space.settings("train")[:4]
    schedule_settings(collection, schedule)
    collection.set_seed(0)
    ids = collection.rollout(6, break_when_any_done=False)[keys.SETTING_ID][:, ::3]
    ids_of = [space.setting_id(s) for s in schedule]
    assert ids.tolist() == [[ids_of[0], ids_of[2]], [ids_of[1], ids_of[3]]]  # copy i: entries i, i + 2

    switch_split(collection, "test")
    test_ids = collection.rollout(3, break_when_any_done=False)[keys.SETTING_ID]
    assert (test_ids >= len(space.settings("train"))).all()


def test_a_batched_base_that_is_not_a_vector_env_is_refused():
    from torchrl.envs import SerialEnv, TransformedEnv

    from torchrl_domino.transforms import ConfounderSampler

    with pytest.raises(ValueError, match="SyncVectorEnv with autoreset_mode=DISABLED"):
        TransformedEnv(SerialEnv(2, lambda: make_env(PENDULUM, 5, 2).base_env), ConfounderSampler())


def test_batched_evaluation_equals_the_settings_one_by_one(tmp_path, smoke):
    """PPO's evaluation (every setting a copy of one vector env, one policy call per step) gives each
    setting the return that an evaluation of that setting alone gives, with that copy's seed."""
    from torchrl_domino.train import build_trainer
    from torchrl_domino.training.config.checks import compose_config

    cfg = compose_config(["recipe=ppo_domino", *smoke, "logger=none", "env.episode_len=30"])
    trainer = build_trainer(cfg, tmp_path)
    train, test = trainer.evaluated_settings["train"], trainer.evaluated_settings["test"]
    batched = trainer.evaluate_policy(trainer.evaluation_env(), trainer.actor, train, test)
    seed = trainer.seed
    for i, (split, setting) in enumerate([("train", s) for s in train] + [("test", s) for s in test]):
        trainer.seed = seed + i  # copy i of the batched evaluation was seeded with its seed + i
        alone = trainer.with_context(trainer.env_factory.evaluation_env([setting]))
        one_by_one = ([setting], []) if split == "train" else ([], [setting])
        only = trainer.evaluate_policy(alone, trainer.actor, *one_by_one)
        alone.close()
        assert only[0].setting_id == batched[i].setting_id
        # the env is bit for bit (the tests above); the policy's matmul on 1 row and on all rows may
        # round the last bit differently, so the returns agree to float32 precision, not to the bit
        assert only[0].episode_return == pytest.approx(batched[i].episode_return, rel=1e-5), i
    trainer.close()
