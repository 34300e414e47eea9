"""budget=official and its ablation cells: the official code's values, per env, composed from the recipes."""

import pytest

from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.config.official_budget import OFFICIAL_ENVS, official_env_budget

OFFICIAL_DYNAMICS_DECAYS = [2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4]  # run_domino.py weight_decays
OFFICIAL_CONTEXT_DECAYS = [2.5e-5, 5e-5, 7.5e-5]  # context_weight_decays


def _composed(*overrides: str):
    cfg = compose_config(["recipe=mb_oracle", "logger=none", *overrides])
    return cfg, {"episode_len": cfg.env.episode_len, "mass_scales": cfg.env.mass_scales}


@pytest.mark.parametrize(
    ("env", "episode_len", "mass_scales"),
    [
        ("halfcheetah_m_d", 1000, "body_mass"),
        ("crippled_ant_m_d", 1000, "body_mass"),
        ("hopper_m_d", 500, "body_mass"),
        ("pendulum_m_l", 500, "mass_and_inertia"),  # config.py: 500, where the registered length is 200
        ("cartpole_swingup_f_l", 500, "mass_and_inertia"),
    ],
)
def test_budget_official_has_the_official_values_per_env(env, episode_len, mass_scales):
    cfg, per_env = _composed(f"env={env}", "budget=official")
    assert per_env == {"episode_len": episode_len, "mass_scales": mass_scales}
    algo = cfg.algo
    assert (algo.iterations, algo.trajectories_per_iteration, algo.epochs) == (10, 20, 50)
    assert (algo.lr, algo.batch_size) == (1e-3, 256)
    assert list(algo.dynamics_weight_decays) == OFFICIAL_DYNAMICS_DECAYS
    assert list(algo.encoder_weight_decays) == OFFICIAL_CONTEXT_DECAYS
    assert (algo.eval_test_settings, algo.interim_eval_test_settings) == (None, None)
    assert (cfg.dynamics.ensemble_size, cfg.planner.num_particles) == (5, 20)
    planner = cfg.planner
    assert (planner.horizon, planner.population, planner.num_elites, planner.iterations) == (30, 200, 50, 5)


def test_the_appendix_budget_is_unchanged():
    cfg, per_env = _composed("env=halfcheetah_m_d", "budget=paper")
    assert per_env == {"episode_len": 200, "mass_scales": "mass_and_inertia"}
    assert (cfg.algo.lr, cfg.algo.batch_size, cfg.dynamics.ensemble_size) == (1e-4, 128, 1)
    assert list(cfg.algo.dynamics_weight_decays) == [] == list(cfg.algo.encoder_weight_decays)
    assert cfg.algo.eval_episode_len is None and cfg.planner.num_particles is None


def test_the_ensemble_cell_changes_the_model_and_the_interim_evaluations_only():
    paper, _ = _composed("env=halfcheetah_m_d", "budget=paper")
    cell, _ = _composed("env=halfcheetah_m_d", "budget=paper_ensemble")
    assert (cell.dynamics.ensemble_size, cell.planner.num_particles) == (5, 5)
    assert (cell.algo.interim_eval_train_settings, cell.algo.interim_eval_test_settings) == (1, 2)
    cell.dynamics.ensemble_size = paper.dynamics.ensemble_size
    cell.planner.num_particles = paper.planner.num_particles
    cell.algo.interim_eval_train_settings = paper.algo.interim_eval_train_settings
    cell.algo.interim_eval_test_settings = paper.algo.interim_eval_test_settings
    assert (cell.algo, cell.env, cell.loss, cell.planner, cell.dynamics) == (
        paper.algo, paper.env, paper.loss, paper.planner, paper.dynamics,
    )  # fmt: skip


def test_the_combined_cell_is_the_three_ingredients_together():
    combined, per_env = _composed("env=halfcheetah_m_d", "budget=paper_combined")
    optim, _ = _composed("env=halfcheetah_m_d", "budget=paper_optim")
    ensemble, _ = _composed("env=halfcheetah_m_d", "budget=paper_ensemble")
    for key in ("lr", "batch_size", "dynamics_weight_decays", "encoder_weight_decays"):
        assert combined.algo[key] == optim.algo[key], key
    assert combined.algo.interim_eval_test_settings == ensemble.algo.interim_eval_test_settings
    assert (combined.planner, combined.dynamics) == (ensemble.planner, ensemble.dynamics)
    assert per_env == {"episode_len": 200, "mass_scales": "body_mass"}


@pytest.mark.parametrize(
    ("budget", "changed"),
    [
        ("paper_optim", {"lr": 1e-3, "batch_size": 256}),
        ("paper_body_mass", {"mass_scales": "body_mass"}),
        (
            "paper_long_episodes",
            {"episode_len": 1000, "trajectories_per_iteration": 2, "eval_episode_len": 200},
        ),
    ],
)
def test_each_ablation_cell_changes_paper_in_its_ingredient_only(budget, changed):
    paper, _ = _composed("env=halfcheetah_m_d", "budget=paper")
    cell, _ = _composed("env=halfcheetah_m_d", f"budget={budget}")
    flat = {
        **{k: cell.algo[k] for k in ("lr", "batch_size", "trajectories_per_iteration", "eval_episode_len")},
        "episode_len": cell.env.episode_len,
        "mass_scales": cell.env.mass_scales,
    }
    assert {k: flat[k] for k in changed} == changed
    for section in ("planner", "dynamics", "loss", "encoder"):
        assert cell[section] == paper[section], section
    steps = cell.algo.iterations * cell.algo.trajectories_per_iteration * cell.env.episode_len
    assert steps == 20_000  # every cell collects the appendix's env steps
    unchanged = {k for k in ("lr", "batch_size", "epochs", "iterations") if k not in changed}
    assert all(cell.algo[k] == paper.algo[k] for k in unchanged)


def test_an_env_the_official_code_does_not_run_is_a_one_line_error():
    with pytest.raises(ValueError, match="unknown env id"):
        official_env_budget("domino_envs/Walker-v0")
    assert len(OFFICIAL_ENVS) == 8
