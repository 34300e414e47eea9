"""The claims' figures (:mod:`torchrl_domino.reporting.comparisons`): seed-by-seed tables and Welch's
test of the claimed pairs, from run summaries written by hand (no training)."""

import math

import pytest

from torchrl_domino.reporting.comparisons import welch
from torchrl_domino.reporting.report import find_runs, main, report


def test_welch_is_the_two_sided_unequal_variance_test():
    # [1, 2, 3] against [4, 5, 6]: t = -3 / sqrt(1/3 + 1/3) = -3.674 on 4 degrees of freedom; the
    # two-sided tail of Student's t(4) beyond 3.674 is 0.0213 (a t-table's figure)
    assert welch([1.0, 2.0, 3.0], [4.0, 5.0, 6.0]) == pytest.approx(0.0213, abs=1e-4)
    # unequal spreads (variances 3 and 1): t = -2 / sqrt(4/3) = -1.732 on Welch-Satterthwaite's
    # (4/3)² / (1²/2 + (1/3)²/2) = 3.2 degrees of freedom, p = 0.176; the pooled test's 4 give 0.158
    assert welch([0.0, 0.0, 3.0], [2.0, 3.0, 4.0]) == pytest.approx(0.176, abs=1e-3)
    assert math.isnan(welch([1.0], [2.0, 3.0]))  # one seed: no spread to test against
    assert math.isnan(welch([1.0, 1.0], [2.0, 2.0]))


def _grid(write_summary, tmp_path, returns_by_recipe):
    for recipe, seeds in returns_by_recipe.items():
        for seed, (train, test) in enumerate(seeds):
            write_summary(
                tmp_path / recipe / f"seed{seed}.json", "ppo", recipe, "pendulum_m_l", seed, [(train, test)]
            )
    return find_runs([tmp_path])


def test_each_claimed_pair_gets_its_gap_and_p_and_a_gap_beyond_noise_is_bold(write_summary, tmp_path):
    runs = _grid(
        write_summary,
        tmp_path,
        {
            "ppo_domino": [(-100, -400), (-200, -500), (-300, -600)],
            "ppo_mino": [(-400, -400), (-500, -600), (-600, -500)],
            "ppo_none": [(-250, -500)],
        },
    )
    lines = report(runs, ["comparisons"]).splitlines()
    assert lines[2] == (
        "| env | comparison | seeds | train return | test return | train, last 5 evals | test, last 5 evals |"
    )
    # train: -200 against -500, each with std 100: t = 3.674, p = 0.0213; test: the same means (-500)
    assert lines[4] == (
        "| pendulum_m_l | PPO+DOMINO − PPO+MINO | 3 / 3 | **+300, p = 0.021** | +0, p = 1.000 "
        "| **+300, p = 0.021** | +0, p = 1.000 |"
    )
    # one seed of plain PPO: a gap, no test; no oracle, no T-MCL: no row of theirs
    assert lines[5] == (
        "| pendulum_m_l | PPO+DOMINO − plain PPO | 3 / 1 | +50, p — | +0, p — | +50, p — | +0, p — |"
    )
    assert len(lines) == 6


def test_the_per_seed_table_leaves_a_missing_seed_blank(write_summary, tmp_path):
    runs = _grid(
        write_summary, tmp_path, {"ppo_domino": [(-100, -400), (-300, -600)], "ppo_none": [(-250, -500)]}
    )
    lines = report(runs, ["per-seed"]).splitlines()
    assert lines[2] == "| env | method | seed 0 | seed 1 | mean ± std |"
    assert lines[4] == "| pendulum_m_l | PPO+DOMINO | -100 / -400 | -300 / -600 | -200 ± 141 / -500 ± 141 |"
    assert lines[5] == "| pendulum_m_l | plain PPO | -250 / -500 |  | -250 / -500 |"


def test_a_document_block_names_its_view_and_an_unknown_view_is_a_one_line_error(
    write_summary, tmp_path, monkeypatch
):
    _grid(
        write_summary,
        tmp_path / "runs",
        {"ppo_domino": [(-100, -400), (-300, -600)], "ppo_none": [(-250, -500)]},
    )
    monkeypatch.chdir(tmp_path)
    document = tmp_path / "results.md"
    block = "<!-- report{}: runs -->\n<!-- /report -->\n"
    document.write_text(block.format(" --comparisons") + block.format(""))
    main(["--update", str(document)])
    comparisons, tables = document.read_text().split("<!-- report: runs -->")
    assert "PPO+DOMINO − plain PPO" in comparisons and "± 141" not in comparisons
    assert "| pendulum_m_l | PPO+DOMINO | 2 | -200 ± 141 |" in tables and "−" not in tables
    document.write_text("<!-- report --ranks: runs -->\n<!-- /report -->\n")
    allowed = "choose from tables, per-seed, comparisons"
    with pytest.raises(SystemExit, match=rf"unknown report view 'ranks'; {allowed}"):
        main(["--update", str(document)])


def test_a_pair_is_compared_within_one_variant_never_across(write_summary, tmp_path):
    eight_envs = ("env.num_envs=8",)
    for recipe, extra, train in [
        ("ppo_oracle", eight_envs, -100),
        ("ppo_none", eight_envs, -300),
        ("ppo_none", (), -900),  # the default variant: no oracle of its own to be compared with
    ]:
        for seed in range(2):
            write_summary(
                tmp_path / recipe / "-".join(extra) / f"seed{seed}.json",
                "ppo",
                recipe,
                "pendulum_m_l",
                seed,
                [(train + 10 * seed, -500)],
                extra=extra,
            )
    rows = [line for line in report(find_runs([tmp_path]), ["comparisons"]).splitlines() if "−" in line]
    assert len(rows) == 1
    assert rows[0].startswith(
        "| pendulum_m_l | PPO+oracle (true confounders) [env.num_envs=8] − plain PPO [env.num_envs=8] "
        "| 2 / 2 | **+200, p = 0.001** |"  # t = 28.3 on 2 degrees of freedom
    )
