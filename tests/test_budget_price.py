"""The price arithmetic of a model-based budget (analysis/budget_price.py) on the composed recipes."""

import math

from torchrl_domino.analysis.budget_price import budget_counts, gradient_steps, linear_flops
from torchrl_domino.planners.optimizer import icem_evaluations
from torchrl_domino.training.config.checks import compose_config

HALFCHEETAH_SHAPES = [(43, 200), (200, 200), (200, 200), (200, 200), (200, 102)]  # oracle context: 2 × 10


def _counts(budget: str):
    cfg = compose_config(["recipe=mb_none", "env=halfcheetah_m_d", f"budget={budget}", "logger=none"])
    return budget_counts(cfg, num_train_settings=25, num_test_settings=16, layer_shapes=HALFCHEETAH_SHAPES)


def test_the_paper_budget_plans_collection_and_evaluation_at_their_batch_sizes():
    counts = _counts("paper")
    assert counts.env_steps == 20_000
    calls = {phase.phase: (phase.calls, phase.batch) for phase in counts.phases}
    assert calls == {
        "collect": (9 * 200, 10),  # iteration 0 acts at random
        "evaluate (interim)": (9 * 200, 2 + 4),
        "evaluate (final)": (200, 8 + 16),
    }
    assert counts.planned_env_steps == 9 * 200 * 10 + 9 * 200 * 6 + 200 * 24
    assert counts.rows_per_env_call == 200 * 1 * 30 * 5 and counts.ensemble_size == 1
    assert counts.every_member_rows == counts.model_rows == counts.planned_env_steps * 30_000
    assert counts.gradient_steps == sum(50 * math.ceil(2000 * (i + 1) / 128) for i in range(10))


def test_the_official_budget_pays_for_particles_members_and_longer_episodes():
    counts = _counts("official")
    assert counts.env_steps == 200_000 and counts.episode_len == 1000
    calls = {phase.phase: (phase.calls, phase.batch) for phase in counts.phases}
    assert calls["collect"] == (9 * 1000, 20)
    assert calls["evaluate (interim)"] == (9 * 1000, 24) and calls["evaluate (final)"] == (1000, 24)
    assert counts.rows_per_env_call == 200 * 20 * 30 * 5
    assert counts.every_member_rows == 5 * counts.model_rows  # the generic path: every member, every row
    assert counts.planning_flops_every_member == 5 * counts.planning_flops  # one member a particle
    paper = _counts("paper")
    assert counts.gradient_steps == gradient_steps(10, 20_000, 50, 256)
    assert counts.model_rows / paper.model_rows > 100  # the ~200× of planning the issue names


def test_linear_flops_count_two_per_multiply_add():
    assert linear_flops([(3, 4), (4, 2)]) == 2 * (12 + 8)
    assert linear_flops(HALFCHEETAH_SHAPES) == 2 * (43 * 200 + 3 * 200 * 200 + 200 * 102)


def test_planner_icem_is_priced_by_its_decaying_population_and_carried_elites():
    cfg = compose_config(
        ["recipe=mb_none", "env=halfcheetah_m_d", "budget=paper", "planner=icem", "logger=none"]
    )
    counts = budget_counts(cfg, num_train_settings=25, num_test_settings=16, layer_shapes=HALFCHEETAH_SHAPES)
    assert counts.rows_per_env_call == icem_evaluations(200, 50, 5, 1.25, 0.3, horizon=30)
    assert counts.rows_per_env_call < _counts("paper").rows_per_env_call
