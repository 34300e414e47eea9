"""The sweep's table and the learning-curve plot, on run directories written by hand (no training)."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from plot_curves import load_curves, method_colours, plot
from reproduce_ppo import MODEL_FREE
from sweep import mean_std


def write_run(out: Path, env: str, method: str, seed: int, returns: list[tuple[float, float]]) -> None:
    history = [
        {
            "frames": 100 * (i + 1),
            "scalars": {"collect/frames": 100.0 * (i + 1), "eval/train/return": tr, "eval/test/return": te},
        }
        for i, (tr, te) in enumerate(returns)
    ]
    directory = MODEL_FREE.run_dir(out, env, method, seed)
    directory.mkdir(parents=True)
    (directory / "results.json").write_text(json.dumps({"algo": "ppo", "seconds": 60.0, "history": history}))


def test_the_table_is_mean_and_std_of_the_last_evaluation_over_seeds(tmp_path):
    write_run(tmp_path, "pendulum_m_l", "domino", 0, [(-900.0, -1000.0), (-400.0, -500.0)])
    write_run(tmp_path, "pendulum_m_l", "domino", 1, [(-900.0, -1000.0), (-600.0, -700.0)])
    write_run(tmp_path, "pendulum_m_l", "none", 0, [(-800.0, -900.0)])
    committed = tmp_path / "results"
    table = MODEL_FREE.table(tmp_path, committed, ["pendulum_m_l"], ["domino", "mino", "none"], [0, 1])
    lines = table.splitlines()
    # over seeds 0 and 1, the last evaluation: train (-400, -600), test (-500, -700); the mean of the
    # last 5 (here both) evaluations: train (-650, -750), test (-750, -850)
    assert lines[2] == (
        "| pendulum_m_l | PPO+DOMINO | 2 | -500 ± 141 | -600 ± 141 | -700 ± 71 | -800 ± 71 | 60 |"
    )
    assert lines[3] == "| pendulum_m_l | plain PPO | 1 | -800 | -900 | -800 | -900 | 60 |"
    assert len(lines) == 4  # no MINO run: no row


def test_pending_runs_skip_finished_ones_seeds_outermost(tmp_path):
    write_run(tmp_path, "pendulum_m_l", "domino", 0, [(0.0, 0.0)])
    envs = ["pendulum_m_l", "cartpole_swingup_f_l"]
    pending = MODEL_FREE.pending(tmp_path, tmp_path / "results", envs, ["domino", "none"], [0, 1])
    assert pending[:3] == [
        ("pendulum_m_l", "none", 0),
        ("cartpole_swingup_f_l", "domino", 0),
        ("cartpole_swingup_f_l", "none", 0),
    ]
    assert len(pending) == 7


def test_finished_runs_are_committed_and_a_committed_run_is_neither_rerun_nor_lost(tmp_path):
    runs, committed = tmp_path / "runs", tmp_path / "results"
    write_run(runs, "pendulum_m_l", "domino", 0, [(-900.0, -1000.0)])
    assert MODEL_FREE.pending(runs, committed, ["pendulum_m_l"], ["domino"], [0]) == []
    summary = committed / "pendulum_m_l" / "domino" / "seed0.json"
    assert json.loads(summary.read_text())["history"][0]["scalars"]["eval/test/return"] == -1000.0
    fresh_machine = tmp_path / "elsewhere"  # no run directories: the committed summary alone
    assert MODEL_FREE.pending(fresh_machine, committed, ["pendulum_m_l"], ["domino", "none"], [0]) == [
        ("pendulum_m_l", "none", 0)
    ]
    table = MODEL_FREE.table(fresh_machine, committed, ["pendulum_m_l"], ["domino"], [0])
    assert "| pendulum_m_l | PPO+DOMINO | 1 | -900 | -1000 |" in table


def test_a_stopped_run_resumes_from_its_checkpoint(tmp_path):
    directory = MODEL_FREE.run_dir(tmp_path, "pendulum_m_l", "domino", 0)
    assert "recipe=ppo_domino" in MODEL_FREE.command(directory, "pendulum_m_l", "domino", 0, "paper", [])
    (directory / "checkpoints").mkdir(parents=True)
    (directory / "checkpoints" / "last.pt").write_bytes(b"")
    command = MODEL_FREE.command(directory, "pendulum_m_l", "domino", 0, "paper", [])
    assert command[-1] == f"resume={directory}"


def test_the_curves_are_drawn_per_env_and_split(tmp_path):
    pytest.importorskip("matplotlib")
    write_run(tmp_path, "pendulum_m_l", "domino", 0, [(-900.0, -1000.0), (-400.0, -500.0)])
    write_run(tmp_path, "pendulum_m_l", "domino", 1, [(-800.0, -900.0), (-500.0, -600.0)])
    curves = load_curves(tmp_path)
    (runs,) = curves["pendulum_m_l"].values()
    assert list(curves["pendulum_m_l"]) == ["PPO+DOMINO"] and len(runs) == 2
    figure = tmp_path / "curves.png"
    plot(curves, figure, "test")
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_method_has_one_colour_in_every_panel():
    curves = {"cartpole": {"PPO+DOMINO": [], "plain PPO": []}, "pendulum": {"PPO+MINO": [], "plain PPO": []}}
    assert method_colours(curves) == {"PPO+DOMINO": "C0", "PPO+MINO": "C1", "plain PPO": "C2"}


def test_no_finished_run_is_a_one_line_error(tmp_path):
    with pytest.raises(SystemExit, match="no finished run"):
        load_curves(tmp_path)


def test_returns_are_whole_numbers_and_small_errors_keep_their_digits():
    assert mean_std([-618.8]) == "-619"
    assert mean_std([-400.0, -800.0]) == "-600 ± 283"
    assert mean_std([0.0123, 0.0125]) == "0.0124 ± 0.00014"


def test_identifiability_summary_lines_use_the_default_domino_and_the_oracle_gap():
    from identifiability import summary_lines

    def run(method, r2_mass, r2_length, multi, steps=1000, encoder="set"):
        probes = {"ridge": {"mass": {"held_out": r2_mass}, "length": {"held_out": r2_length}}, "mlp": {}}
        prediction = {"rest": {"multi_step_mse": multi}, "start": {"multi_step_mse": multi}}
        return {"env": "pendulum_m_l", "method": method, "encoder": encoder, "steps": steps,
                "probes": probes, "prediction": prediction}  # fmt: skip

    results = [
        run("domino", 0.1, 0.2, 0.9, steps=200),  # a shorter training: not the one summarised
        run("domino", 0.72, 0.95, 0.4),
        run("none", 0.0, 0.0, 1.0, encoder="none"),
        run("oracle", 1.0, 1.0, 0.2, encoder="oracle"),
    ]
    assert summary_lines(results) == ["\nmin_r2_train=0.720", "min_gap_closed=0.750"]  # (1 - .4) / (1 - .2)
    variant = {**run("domino", 0.99, 0.99, 0.2), "variant": {"infonce_weight": 0.3}}
    assert summary_lines([*results, variant]) == summary_lines(results)  # the presets' defaults only
    flat = run("domino", 0.99, 0.99, 0.2, encoder="mlp", steps=12000)  # longer, but not the default
    assert summary_lines([*results, flat]) == summary_lines(results)  # the recipes' default encoder


def test_the_benchmark_summarises_the_encoder_the_recipes_default_to():
    from identifiability import DEFAULT_ENCODER

    from torchrl_domino.training.config_checks import compose_config

    assert compose_config(["logger=none"]).encoder.architecture == DEFAULT_ENCODER


def test_identifiability_variants_apply_where_they_mean_something_and_name_their_runs(tmp_path):
    from argparse import Namespace

    from identifiability import parse_variant, planned_runs, result_path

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
