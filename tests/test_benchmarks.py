"""The benchmarks' own logic: identifiability's summary lines and variants, on data written by hand;
pearl_step's plain step against the trainer's, at small sizes, and its paper-budget arithmetic."""

import pytest


def test_identifiability_summary_lines_use_the_default_domino_and_the_oracle_gap():
    from torchrl_domino.analysis.identifiability import summary_lines

    def run(method, r2_mass, r2_length, multi, steps=1000, encoder="set", gaps=(0.5, 0.8)):
        probes = {"ridge": {"mass": {"held_out": r2_mass}, "length": {"held_out": r2_length}}, "mlp": {}}
        probes["disentanglement"] = dict(zip(("mass", "length"), gaps, strict=True))
        prediction = {"rest": {"multi_step_mse": multi}, "start": {"multi_step_mse": multi}}
        return {"env": "pendulum_m_l", "method": method, "encoder": encoder, "steps": steps,
                "probes": probes, "prediction": prediction}  # fmt: skip

    results = [
        run("domino", 0.1, 0.2, 0.9, steps=200),  # a shorter training: not the one summarised
        run("domino", 0.72, 0.95, 0.4),
        run("none", 0.0, 0.0, 1.0, encoder="none"),
        run("oracle", 1.0, 1.0, 0.2, encoder="oracle"),
    ]
    # (1 - .4) / (1 - .2) closed; the smaller per-confounder head gap of the summarised domino
    expected = ["\nmin_r2_train=0.720", "min_gap_closed=0.750", "min_disentanglement=0.500",
                "min_disentanglement_factored=n/a"]  # fmt: skip
    assert summary_lines(results) == expected
    seed1 = {**run("domino", 0.72, 0.95, 0.4, gaps=(0.3, 0.9)), "seed": 1}
    assert summary_lines([*results, seed1])[-2] == "min_disentanglement=0.400"  # seeds averaged
    factored = [run("domino_factored", 0.8, 0.9, 0.4, gaps=(0.7, 0.9)),
                {**run("domino_factored", 0.8, 0.9, 0.4, gaps=(0.5, 0.9)), "seed": 1}]  # fmt: skip
    assert summary_lines([*results, *factored])[-1] == "min_disentanglement_factored=0.600"
    longer = [run(m, 0.0, 0.0, 9.0, steps=12000, encoder=m) for m in ("none", "oracle")]
    assert summary_lines([*results, *longer]) == expected  # none and oracle at domino's own steps
    variant = {**run("domino", 0.99, 0.99, 0.2), "variant": {"infonce_weight": 0.3}}
    assert summary_lines([*results, variant]) == summary_lines(results)  # the presets' defaults only
    flat = run("domino", 0.99, 0.99, 0.2, encoder="mlp", steps=12000)  # longer, but not the default
    assert summary_lines([*results, flat]) == summary_lines(results)  # the recipes' default encoder


def test_the_benchmark_summarises_the_encoder_the_recipes_default_to():
    from torchrl_domino.analysis.identifiability import DEFAULT_ENCODER
    from torchrl_domino.training.config.checks import compose_config

    assert compose_config(["logger=none"]).encoder.architecture == DEFAULT_ENCODER


def test_identifiability_variants_apply_where_they_mean_something_and_name_their_runs(tmp_path):
    from argparse import Namespace

    from torchrl_domino.analysis.identifiability import parse_variant, planned_runs, result_path

    weight, longer = parse_variant("infonce_weight=0.3"), parse_variant("history_len=30")
    assert longer == {"history_len": 30} and isinstance(longer["history_len"], int)
    args = Namespace(
        envs=["pendulum_m_l"], seeds=[0], methods=["domino", "none", "supervised"], encoders=["set"],
        steps=[3000], variants=[{}, weight, longer],
    )  # fmt: skip
    runs = {(r.method, tuple(r.variant)) for r in planned_runs(args)}
    assert runs == {
        ("domino", ()), ("domino", ("infonce_weight",)), ("domino", ("history_len",)),
        ("none", ()), ("supervised", ()), ("supervised", ("history_len",)),
    }  # fmt: skip
    paths = {result_path(tmp_path, r).parent.name for r in planned_runs(args) if r.method == "domino"}
    names = {"domino-set-3000", "domino-set-3000-infonce_weight=0.3", "domino-set-3000-history_len=30"}
    assert paths == names
    with pytest.raises(SystemExit, match="'temperature' is not allowed; choose from episodes_per_setting, "):
        parse_variant("temperature=1")
    in_batch = parse_variant("negatives=in_batch")
    assert in_batch == {"negatives": "in_batch"}
    args.variants, args.methods = [in_batch], ["domino", "none"]
    assert [result_path(tmp_path, r).parent.name for r in planned_runs(args)] == [
        "domino-set-3000-negatives=in_batch"
    ]
    with pytest.raises(
        SystemExit, match="negatives='inbatch' is not allowed; choose one of sampled, in_batch"
    ):
        parse_variant("negatives=inbatch")


def test_the_plain_pearl_step_moves_the_weights_as_the_trainer_does(tmp_path):
    from torchrl_domino.benchmarking.pearl_step import (
        TOLERANCE,
        PlainPEARLStep,
        build,
        check_agreement,
        paper_budget,
    )

    small = ["algo.hidden_sizes=[32,32]", "algo.encoder_hidden_sizes=[16]", "algo.meta_batch=3",
             "algo.batch_size=8", "algo.embedding_batch_size=4"]  # fmt: skip
    trainer = build("pendulum_m_l", 5, 0, tmp_path, small)
    try:
        gaps = check_agreement(trainer, PlainPEARLStep(trainer), seed=0)
        assert all(gaps[name] <= limit for name, limit in TOLERANCE.items()), gaps
        # the paper budget's schedule (docs/results.md): 125 x 2000 initial steps, then 5000 a iteration
        budget = paper_budget("pendulum_m_l", trainer)
        assert (budget["pool"], budget["iterations"], budget["steps"]) == (250_000, 50, 200_000)
    finally:
        trainer.close()


def test_identifiability_spread_table_gives_mean_and_std_over_seeds_and_each_heads_term():
    from torchrl_domino.analysis.identifiability import spread_table

    def run(seed, mass, gap, heads, multi_step_mse):
        probes = {
            "ridge": {"mass": {"held_out": mass, "test": mass}, "length": {"held_out": 0.9, "test": 0.8}},
            "mlp": {},
            "disentanglement": {"mass": gap, "length": 0.0},
        }
        last = {f"infonce_trajectory_head{i}": v for i, v in enumerate(heads)}
        prediction = {"rest": {"multi_step_mse": multi_step_mse}}
        return {"env": "pendulum_m_l", "method": "domino", "encoder": "set", "steps": 12000, "seed": seed,
                "probes": probes, "prediction": prediction, "last_losses": last}  # fmt: skip

    lines = spread_table([run(0, 0.6, 0.5, (2.0, 1.0), 0.1), run(1, 0.8, 0.7, (2.2, 0.0), 0.3)])
    row = lines[-1]
    assert row.startswith(
        "| domino, set | 12000 | 0,1 | 0.70 ± 0.14 / 0.70 ± 0.14 | 0.90 ± 0.00 / 0.80 ± 0.00"
    )
    assert row.endswith("| 0.60 ± 0.14 | 0.00 ± 0.00 | 0.2000 ± 0.1414 | 2.10 ± 0.14, 0.50 ± 0.71 |")


def test_the_gymnasium_floor_runs_the_trainers_own_policy(tmp_path):
    """ppo_throughput's hand-written loop acts as the PPO actor does: the same deterministic action
    from the same observation and history, and the TanhNormal log-probability written out."""
    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_domino.benchmarking.ppo_throughput import GymnasiumLoop, build_ppo_trainer

    trainer = build_ppo_trainer("pendulum_m_l", tmp_path)
    try:
        floor = GymnasiumLoop(trainer, None, seed=0)
        floor.run(12)  # a history with 10 valid slots of 12 steps
        inputs = TensorDict(
            {
                "observation": torch.from_numpy(floor.obs),
                "history": torch.from_numpy(floor.history),
                "history_mask": torch.from_numpy(floor.mask),
            },
            batch_size=[len(floor.envs)],
        )
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            expected = trainer.actor(trainer.encoder(inputs))
        action, _ = floor.act(deterministic=True)
        assert torch.allclose(torch.from_numpy(action), expected["action"], atol=1e-5)
        torch.manual_seed(0)
        sampled, log_prob = floor.act(deterministic=False)
        with torch.no_grad():
            dist = trainer.actor.get_dist(expected)
            reference = dist.log_prob(torch.from_numpy(sampled))
        assert torch.allclose(log_prob, reference, atol=1e-3)
    finally:
        trainer.close()


def test_the_ppo_diagnostics_score_a_runs_critic_and_its_use_of_the_context(tmp_path, run_train, smoke):
    """critic_fit and context_use on a smoke PPO+oracle run: the critic's explained variance on fresh
    batches, and the return under each way of giving the context."""
    import torch

    from torchrl_domino.analysis.context_use import WAYS, context_use
    from torchrl_domino.analysis.critic_fit import critic_fit
    from torchrl_domino.analysis.loading import load_run

    run_dir = tmp_path / "run"
    run_train("recipe=ppo_oracle", *smoke, f"hydra.run.dir={run_dir}")
    fit = critic_fit(run_dir, batches=2, seed=0)
    assert fit["scaled"] and fit["explained_variance"] <= 1.0 and fit["target_std"] > 0
    # scored in the unit the critic learnt: the run's own scaler, loaded with its policy
    saved = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)["return_scaler"]
    assert float(saved["return_stats.std"][0]) != 1.0
    assert load_run(run_dir).trainer.return_scaler.scale == float(saved["return_stats.std"][0])
    scores = context_use(run_dir, episodes=2, seed=0)
    assert list(scores) == list(WAYS)  # the oracle: every way, ``clipped`` included
    # on train settings the oracle's context is in range, so clipping it changes nothing
    assert scores["clipped"]["train"] == pytest.approx(scores["true"]["train"], rel=1e-6)
    for splits in scores.values():
        assert set(splits) == {"train", "test"}
        assert all(mean <= 0 and error >= 0 for mean, error in splits.values())  # Pendulum's rewards are ≤ 0
