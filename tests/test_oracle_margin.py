"""The oracle-margin rows (analysis/oracle_margin.py) from run summaries: per-step returns, margin, p."""

import json
import math

import pytest

from torchrl_domino.analysis.oracle_margin import margin_row, margin_rows, margin_table
from torchrl_domino.reporting.run_summaries import read_summary


def _summary(tmp_path, budget, method, seed, test_return, train_return, episode_len=200):
    rows = [
        {"split": "train", "setting_id": 1, "confounders": {}, "episode_return": train_return,
         "episode_len": episode_len, "one_step_mse": 0.1, "multi_step_mse": 0.2},
        {"split": "test", "setting_id": 30, "confounders": {}, "episode_return": test_return,
         "episode_len": episode_len, "one_step_mse": 0.1, "multi_step_mse": 0.2},
    ]  # fmt: skip
    summary = {
        "algo": "model_based",
        "choices": {"env": "halfcheetah_m_d", "budget": budget, "loss": method, "algo": "mb"},
        "overrides": [f"recipe=mb_{method}", "env=halfcheetah_m_d", f"budget={budget}", f"seed={seed}"],
        "seed": seed,
        "seconds": 600.0 * (seed + 1),
        "history": [{"scalars": {}, "results": rows}],
    }
    path = tmp_path / f"mb_{budget}" / "halfcheetah_m_d" / method / f"seed{seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary))
    return path


def test_returns_are_per_step_and_the_margin_is_oracle_minus_none_with_welch(tmp_path):
    for seed, (oracle, none) in enumerate([(400.0, 100.0), (440.0, 120.0), (420.0, 80.0)]):
        _summary(tmp_path, "paper", "oracle", seed, oracle, 2 * oracle)
        _summary(tmp_path, "paper", "none", seed, none, 2 * none)
    (row,) = margin_rows(tmp_path, ["paper"], "halfcheetah_m_d")
    assert row.per_step[("oracle", "test")] == (2.0, 2.2, 2.1)
    assert row.per_step[("none", "train")] == (1.0, 1.2, 0.8)
    gap, p = row.margin("test")
    assert gap == pytest.approx(1.6) and 0 < p < 0.01
    assert row.seeds("oracle") == 3 and row.seconds["none"] == (600.0, 1200.0, 1800.0)
    table = margin_table([row], {"paper": "baseline"})
    assert p < 0.001
    assert "| `paper`: baseline | 3 / 3 | 2.10 ± 0.10 | 0.50 ± 0.10 | +1.60, p < 0.001 |" in table


def test_episodes_of_another_length_compare_per_step_and_one_seed_has_no_p(tmp_path):
    oracle = read_summary(_summary(tmp_path, "paper_long_episodes", "oracle", 0, 1000.0, 1000.0, 1000))
    none = read_summary(_summary(tmp_path, "paper_long_episodes", "none", 0, 500.0, 500.0, 1000))
    row = margin_row("paper_long_episodes", [oracle, none])
    gap, p = row.margin("test")
    assert gap == pytest.approx(0.5) and math.isnan(p)
    assert "+0.50 |" in margin_table([row], {})


def test_a_cell_without_runs_is_a_row_of_dashes(tmp_path):
    (row,) = margin_rows(tmp_path, ["paper_body_mass"], "halfcheetah_m_d")
    assert all(math.isnan(v) for v in row.margin("test"))
    assert "| `paper_body_mass`:  | 0 / 0 | — |" in margin_table([row], {})


def test_the_ceiling_is_the_cells_own_or_the_budget_it_shares(tmp_path):
    ceiling = tmp_path / "planner_ceiling" / "paper" / "halfcheetah_m_d"
    ceiling.mkdir(parents=True)
    (ceiling / "seed0.json").write_text(json.dumps({"means": {"train": 7.0, "test": 40.0}}))
    (ceiling / "seed1.json").write_text(json.dumps({"means": {"train": 8.0, "test": 50.0}}))
    shared, own = margin_rows(
        tmp_path, ["paper_optim", "paper_body_mass"], "halfcheetah_m_d", {"paper_optim": "paper"}
    )
    assert shared.ceiling == {"test": 45.0, "train": 7.5} and own.ceiling is None
    assert "| 45.00 / 7.50 |" in margin_table([shared], {})


def test_the_table_in_results_md_is_the_committed_summaries():
    from pathlib import Path

    from torchrl_domino.analysis.oracle_margin import CEILING_OF, CELLS, with_table

    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "results.md").read_text()
    rows = margin_rows(root / "results", list(CELLS), "halfcheetah_m_d", CEILING_OF)
    assert with_table(doc, margin_table(rows, CELLS)) == doc  # regenerate: oracle_margin.py --update
    with pytest.raises(ValueError, match="no '<!-- oracle-margin table"):
        with_table("no block here", "table")
