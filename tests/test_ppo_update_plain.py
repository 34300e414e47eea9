"""The plain-PyTorch PPO update that ``benchmarks/ppo_throughput.py`` times ours against
(:class:`~torchrl_domino.benchmarking.ppo_throughput.PlainPPOUpdate`) computes what the trainer's update
computes: the same advantages, loss terms and parameters after one Adam step, and after a whole update
of several minibatches."""

import pytest

TOLERANCE = 1e-5


@pytest.mark.parametrize("recipe", ["ppo_domino", "ppo_none"])
def test_the_plain_update_equals_the_trainers_on_a_tiny_batch(tmp_path, recipe):
    from torchrl_domino.benchmarking.ppo_throughput import (
        build_ppo_trainer,
        collect_batch,
        compare_with_plain,
    )

    # 2 envs x 12 steps: 24 frames, 2 epochs of 4 minibatches of 6
    overrides = ("algo.rollout_len=12", "algo.epochs=2", "algo.total_frames=24", "algo.eval_every=24")
    trainer = build_ppo_trainer("pendulum_m_l", tmp_path, recipe=recipe, overrides=overrides)
    try:
        batch = collect_batch(trainer)
        assert batch.shape == (2, 12)
        before = [p.detach().clone() for p in trainer.loss_module.parameters()]
        differences = compare_with_plain(trainer, batch)
        expected = {"step_advantage", "step_value_target", "step_loss_objective", "step_loss_entropy",
                    "step_loss_critic", "step_kl", "step_entropy", "step_parameters",
                    "update_parameters", "update_input_norms", "update_scalars"}  # fmt: skip
        assert set(differences) == expected
        assert max(differences.values()) < TOLERANCE, differences
        # the trainer is left as it was
        after = list(trainer.loss_module.parameters())
        assert all((a == b).all() for a, b in zip(before, after, strict=True))
    finally:
        trainer.close()


def test_a_changed_plain_update_is_caught(tmp_path):
    """The comparison is not vacuous: a plain update with another entropy coefficient differs."""
    from torchrl_domino.benchmarking import ppo_throughput

    overrides = ("algo.rollout_len=12", "algo.epochs=1", "algo.total_frames=24", "algo.eval_every=24")
    trainer = ppo_throughput.build_ppo_trainer(
        "pendulum_m_l", tmp_path, recipe="ppo_none", overrides=overrides
    )
    original = ppo_throughput.PlainPPOUpdate.__init__

    def changed(self, trainer):
        original(self, trainer)
        self.entropy_coeff *= 10

    try:
        batch = ppo_throughput.collect_batch(trainer)
        ppo_throughput.PlainPPOUpdate.__init__ = changed
        differences = ppo_throughput.compare_with_plain(trainer, batch)
        assert differences["step_loss_entropy"] > 1e-4
        assert differences["update_parameters"] > TOLERANCE
    finally:
        ppo_throughput.PlainPPOUpdate.__init__ = original
        trainer.close()
