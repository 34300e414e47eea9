"""``python -m torchrl_domino.reporting.report``: tables and curves from run summaries written by hand
(no training), the committed docs' tables, and the reproduction grids' committed summaries."""

import shutil
from pathlib import Path

import pytest

from torchrl_domino.reporting.report import find_runs, main, mean_std, plot_curves, report, update_document

ROOT = Path(__file__).resolve().parents[1]


def test_the_table_is_mean_and_std_of_the_last_evaluation_over_seeds(write_summary, tmp_path):
    write_summary(
        tmp_path / "a" / "results.json", "ppo", "ppo_domino", "pendulum_m_l", 0, [(-900, -1000), (-400, -500)]
    )
    write_summary(
        tmp_path / "b" / "results.json", "ppo", "ppo_domino", "pendulum_m_l", 1, [(-900, -1000), (-600, -700)]
    )
    write_summary(tmp_path / "c" / "results.json", "ppo", "ppo_none", "pendulum_m_l", 0, [(-800, -900)])
    lines = report(find_runs([tmp_path])).splitlines()
    # over seeds 0 and 1, the last evaluation: train (-400, -600), test (-500, -700); the mean of the
    # last 5 (here both) evaluations: train (-650, -750), test (-750, -850); at the paper's budget,
    # beside the paper's Table 1 figure, which plain PPO has none of
    assert lines[0].endswith("| s/run | paper's train / test (Tables 1-2) |")
    assert lines[2] == (
        "| pendulum_m_l | PPO+DOMINO | 2 | -500 ± 141 | -600 ± 141 | -700 ± 71 | -800 ± 71 | 60 "
        "| -405 ± 139 / -436 ± 146 |"
    )
    assert lines[3] == "| pendulum_m_l | plain PPO | 1 | -800 | -900 | -800 | -900 | 60 | — |"
    assert len(lines) == 4


def test_the_paper_column_is_only_beside_paper_budget_model_free_rows(write_summary, tmp_path):
    medium = tmp_path / "a" / "results.json"
    write_summary(medium, "ppo", "ppo_domino", "pendulum_m_l", 0, [(-1, -2)], budget="medium")
    write_summary(tmp_path / "b" / "results.json", "mb", "mb_domino", "pendulum_m_l", 0, [(-1, -2)])
    runs = find_runs([tmp_path])
    assert len(runs) == 2
    for run in runs:
        assert "Tables 1-2" not in report([run]), run.path
    variant = tmp_path / "c" / "results.json"
    write_summary(variant, "ppo", "ppo_mino", "pendulum_m_l", 0, [(-1, -2)], extra=["encoder=mlp"])
    (variant,) = [run for run in find_runs([tmp_path]) if run.variant]
    assert report([variant]).splitlines()[2].endswith("| — |")  # a variant is not the paper's row


def test_runs_are_found_by_their_summary_not_their_path_and_variants_get_rows(write_summary, tmp_path):
    # the committed layout and a multirun's, mixed; the same run in both is counted once
    write_summary(
        tmp_path / "results" / "pendulum_m_l" / "domino" / "seed0.json",
        "mb",
        "mb_domino",
        "pendulum_m_l",
        0,
        [(-300, -400)],
    )
    write_summary(
        tmp_path / "multirun" / "x" / "results.json", "mb", "mb_domino", "pendulum_m_l", 0, [(-300, -400)]
    )
    write_summary(
        tmp_path / "multirun" / "y" / "results.json", "mb", "mb_domino", "pendulum_m_l", 1, [(-100, -200)]
    )
    variant = tmp_path / "multirun" / "z" / "results.json"
    write_summary(variant, "mb", "mb_domino", "pendulum_m_l", 0, [(0, 0)], extra=["encoder=mlp"])
    (tmp_path / "results" / "notes.json").write_text("[1, 2]")  # not a run summary: ignored
    runs = find_runs([tmp_path])
    assert sorted((run.label, run.seed) for run in runs) == [
        ("DOMINO", 0),
        ("DOMINO", 1),
        ("DOMINO [encoder=mlp]", 0),
    ]
    lines = report(runs).splitlines()
    assert lines[2].startswith("| pendulum_m_l | DOMINO | 2 | -300 ± 141 | 0.5 ± 0 | 2 ± 0 | -200 ± 141 |")
    assert lines[3].startswith("| pendulum_m_l | DOMINO [encoder=mlp] | 1 | 0 |")


def test_several_algos_or_budgets_make_titled_tables(write_summary, tmp_path):
    write_summary(tmp_path / "m" / "seed0.json", "mb", "mb_none", "halfcheetah_m_d", 0, [(1, 2)])
    write_summary(tmp_path / "p" / "seed0.json", "ppo", "ppo_none", "halfcheetah_m_d", 0, [(1, 2)])
    text = report(find_runs([tmp_path]))
    assert "**mb, budget `paper`**" in text and "**ppo, budget `paper`**" in text
    assert "| halfcheetah_m_d | no context | 1 |" in text and "| halfcheetah_m_d | plain PPO | 1 |" in text


def test_a_document_block_is_regenerated_and_a_stale_one_is_caught(
    write_summary, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    write_summary(tmp_path / "runs" / "seed0.json", "mb", "mb_tmcl", "pendulum_m_l", 0, [(-10, -20)])
    document = tmp_path / "results.md"
    document.write_text("# R\n\n<!-- report: runs -->\n| typed by hand |\n<!-- /report -->\n\ntext\n")
    with pytest.raises(SystemExit, match=r"stale report tables for runs; run --update"):
        main(["--check", str(document)])
    main(["--update", str(document)])
    text = document.read_text()
    assert "| pendulum_m_l | T-MCL | 1 | -20 |" in text and text.endswith("<!-- /report -->\n\ntext\n")
    main(["--check", str(document)])  # fresh now
    assert (
        update_document(text, lambda directory, views: "x")
        == "# R\n\n<!-- report: runs -->\nx\n<!-- /report -->\n\ntext\n"
    )


def test_the_docs_tables_are_the_reports_output_of_the_committed_summaries(monkeypatch):
    monkeypatch.chdir(ROOT)
    main(["--check", "docs/results.md"])  # exits 1 if a table was typed or edited by hand


def test_the_curves_are_one_figure_per_algo_and_budget(write_summary, tmp_path):
    pytest.importorskip("matplotlib")
    write_summary(
        tmp_path / "a" / "results.json", "ppo", "ppo_domino", "pendulum_m_l", 0, [(-900, -1000), (-400, -500)]
    )
    write_summary(
        tmp_path / "b" / "results.json", "ppo", "ppo_domino", "pendulum_m_l", 1, [(-800, -900), (-500, -600)]
    )
    (figure,) = plot_curves(find_runs([tmp_path]), tmp_path / "out", dpi=50)
    assert figure.name == "curves_ppo_paper.png" and figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    assert Image.open(figure).size == (500, 170)  # figsize (10, 3.4 × 1 env) at 50 dpi


def test_bad_input_is_a_one_line_error(tmp_path):
    with pytest.raises(SystemExit, match="no run summary"):
        main([str(tmp_path)])
    with pytest.raises(SystemExit, match="is not a directory"):
        main([str(tmp_path / "missing")])


def test_returns_are_whole_numbers_and_small_errors_keep_their_digits():
    assert mean_std([-618.8]) == "-619"
    assert mean_std([-400.0, -800.0]) == "-600 ± 283"
    assert mean_std([0.0123, 0.0125]) == "0.0124 ± 0.00014"


def test_a_grid_seeds_its_multirun_with_the_committed_summaries_and_commits_new_ones(
    write_summary, tmp_path, monkeypatch, run_benchmark
):
    """On a fresh machine a reproduction script puts the committed summaries where the multirun looks,
    so only the cells missing everywhere run; after it, new summaries are copied to the committed tree."""
    from torchrl_domino.reporting import sweep

    out, results = tmp_path / "runs", tmp_path / "results"
    committed = results / "mb_smoke" / "pendulum_m_l" / "domino" / "seed0.json"
    write_summary(committed, "mb", "mb_domino", "pendulum_m_l", 0, [(-1, -2)])
    commands = []

    def fake_run(command, cwd):  # the multirun: it finishes the one cell not committed
        commands.append(command)
        (out / "budget=smoke,env=pendulum_m_l,recipe=mb_none,seed=0").mkdir(parents=True)
        shutil.copyfile(
            committed, out / "budget=smoke,env=pendulum_m_l,recipe=mb_none,seed=0" / "results.json"
        )
        return type("Done", (), {"returncode": 0})()

    monkeypatch.setattr(sweep.subprocess, "run", fake_run)
    argv = ["--budget", "smoke", "--envs", "pendulum_m_l", "--methods", "domino", "none", "--seeds", "0",
            "--out", str(out), "--results", str(results)]  # fmt: skip
    run_benchmark("reproduce_mb", argv)
    (command,) = commands
    assert command[3:8] == ["-m", "recipe=mb_domino,mb_none", "env=pendulum_m_l", "seed=0", "budget=smoke"]
    assert f"hydra.sweep.dir={out}" in command and "hydra/launcher=joblib" in command
    restored = out / "budget=smoke,env=pendulum_m_l,recipe=mb_domino,seed=0" / "results.json"
    assert restored.read_text() == committed.read_text()  # so the multirun skips it
    assert (results / "mb_smoke" / "pendulum_m_l" / "none" / "seed0.json").is_file()


def test_a_method_without_adaptive_planning_is_named_so_and_listed_after_the_method(write_summary, tmp_path):
    for recipe in ("mb_tmcl_noadapt", "mb_ria", "mb_tmcl", "mb_domino_noadapt", "mb_domino"):
        write_summary(tmp_path / recipe / "results.json", "mb", recipe, "pendulum_m_l", 0, [(-300, -400)])
    rows = [line.split(" | ")[1] for line in report(find_runs([tmp_path])).splitlines()[2:]]
    assert rows == [
        "DOMINO",
        "DOMINO w/o adaptive planning",
        "T-MCL",
        "T-MCL w/o adaptive planning",
        "RIA",
    ]


def test_each_method_gets_its_share_of_the_oracles_margin_over_no_context(write_summary, tmp_path):
    for recipe, returns in (
        ("mb_oracle", (-200, -300)),
        ("mb_none", (-600, -300)),
        ("mb_domino", (-300, -400)),
    ):
        write_summary(tmp_path / recipe / "results.json", "mb", recipe, "pendulum_m_l", 0, [returns])
    lines = report(find_runs([tmp_path])).splitlines()
    share = lines.index(
        "| env | method | seeds | test return | test 1-step MSE | test 5-step MSE | train return |"
    )
    # test return: the oracle ties no context (-300 each): no margin to share. The errors tie too (all
    # 0.5 and 2.0). Train return: (-300 - -600) / (-200 - -600) = 0.75. The references get no row.
    assert lines[share + 2 :] == ["| pendulum_m_l | DOMINO | 1 | — | — | — | 0.75 |"]
    write_summary(tmp_path / "x" / "results.json", "mb", "mb_domino", "cartpole_swingup_f_l", 0, [(1, 2)])
    assert "Share of the oracle's margin" not in report(
        [r for r in find_runs([tmp_path]) if r.env != "pendulum_m_l"]
    )


def test_pearl_at_another_budget_joins_ppos_table_with_its_budget_named(write_summary, tmp_path, monkeypatch):
    for recipe, returns in (("ppo_oracle", (-200, -300)), ("ppo_none", (-600, -700))):
        write_summary(tmp_path / "paper" / recipe / "seed0.json", "ppo", recipe, "pendulum_m_l", 0, [returns])
    write_summary(
        tmp_path / "medium" / "pearl" / "seed0.json",
        "pearl",
        "pearl",
        "pendulum_m_l",
        0,
        [(-900, -950)],
        budget="medium",
    )
    text = report(find_runs([tmp_path / "paper", tmp_path / "medium"]))
    assert "**" not in text  # one table, not one per budget
    # beside the paper's PEARL figure (Table 1), and left out of the shares: another budget's margin
    assert (
        "| pendulum_m_l | PEARL [budget=medium] | 1 | -900 | -950 | -900 | -950 | 60 "
        "| -1265 ± 173 / -1293 ± 134 |" in text
    )
    assert "| pendulum_m_l | PEARL [budget=medium] | 1 | —" not in text
    # alone, PEARL keeps its own budget's table; a document block may name both directories
    assert "| pendulum_m_l | PEARL | 1 |" in report(find_runs([tmp_path / "medium"]))
    monkeypatch.chdir(tmp_path)
    document = tmp_path / "results.md"
    document.write_text("<!-- report: paper medium -->\n<!-- /report -->\n")
    main(["--update", str(document)])
    assert "PEARL [budget=medium]" in document.read_text()


def test_a_margin_inside_the_seed_spread_gets_no_share(write_summary, tmp_path):
    # train: the oracle 10 ahead of no context with seed spreads of 141 (Welch's p = 0.95); test:
    # 100 ahead with spreads of 1 (p < 0.001)
    for recipe, seeds in (
        ("ppo_oracle", [(-300, -400), (-100, -402)]),
        ("ppo_none", [(-310, -500), (-110, -502)]),
        ("ppo_domino", [(-305, -450), (-105, -452)]),
    ):
        for seed, returns in enumerate(seeds):
            write_summary(
                tmp_path / recipe / f"seed{seed}.json", "ppo", recipe, "pendulum_m_l", seed, [returns]
            )
    lines = report(find_runs([tmp_path])).splitlines()
    assert lines[-1] == "| pendulum_m_l | PPO+DOMINO | 2 | — | 0.50 | — | 0.50 |"


def test_a_variant_shares_the_margin_of_its_own_oracle_and_no_context(write_summary, tmp_path):
    eight_envs = ("env.num_envs=8",)
    for recipe, extra, train in [
        ("ppo_oracle", (), -300),
        ("ppo_none", (), -500),
        ("ppo_oracle", eight_envs, -100),
        ("ppo_none", eight_envs, -200),
        ("ppo_domino", eight_envs, -150),
    ]:
        write_summary(
            tmp_path / recipe / "-".join(extra) / "seed0.json",
            "ppo",
            recipe,
            "pendulum_m_l",
            0,
            [(train, train)],
            extra=extra,
        )
    shares = report(find_runs([tmp_path])).split("Share of the oracle's margin")[1].splitlines()
    rows = [line for line in shares if line.startswith("| pendulum_m_l")]
    # (-150 - -200) / (-100 - -200) against its own variant's references; against the default ones it
    # would read (-150 - -500) / (-300 - -500) = 1.75; the references themselves get no share row
    assert rows == ["| pendulum_m_l | PPO+DOMINO [env.num_envs=8] | 1 | 0.50 | 0.50 | 0.50 | 0.50 |"]
