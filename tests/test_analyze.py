"""``python -m torchrl_domino.analysis.analyze``: the PNGs of a smoke run, wandb images, the numbers
behind the figures on data with a known answer, and one-line errors for bad input."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from torchrl_domino.analysis import (
    FIGURES,
    AnalysisError,
    AnalysisOptions,
    ContextPoints,
    SettingScore,
    analyze_run,
    figures,
    head_features,
    pca_2d,
    probe_heads,
    tsne_2d,
)
from torchrl_domino.analysis.analyze import main
from torchrl_domino.analysis.pipeline import projection_subset, spread_settings
from torchrl_domino.analysis.probing import leave_one_group_out_r2, ridge_r2

SMOKE = ("budget=smoke", "progress=false")  # and a logger of each fixture's own
FAST = AnalysisOptions(episodes_per_setting=1, train_settings=3, stride=1, progress=False)


@pytest.fixture(scope="module")
def wandb_run(tmp_path_factory, run_train) -> Path:
    """DOMINO (two heads) on Pendulum, logged to an offline wandb run."""
    run_dir = tmp_path_factory.mktemp("analyze") / "domino"
    run_train(*SMOKE, "logger=wandb_offline", f"hydra.run.dir={run_dir}", timeout=600)
    return run_dir


@pytest.fixture(scope="module")
def none_run(tmp_path_factory, run_train) -> Path:
    """No context (``loss=none``), CSV only."""
    run_dir = tmp_path_factory.mktemp("analyze") / "none"
    run_train(*SMOKE, "loss=none", "logger=csv", f"hydra.run.dir={run_dir}", timeout=600)
    return run_dir


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory, run_train) -> Path:
    """PPO on DOMINO's (pre-trained, frozen) encoder, CSV only."""
    run_dir = tmp_path_factory.mktemp("analyze") / "ppo"
    run_train(*SMOKE, "recipe=ppo_domino", "logger=csv", f"hydra.run.dir={run_dir}", timeout=600)
    return run_dir


def png_size(path: Path) -> tuple[int, int]:
    with Image.open(path) as image:
        return image.size


def px(width: float, height: float) -> tuple[int, int]:
    return round(width * figures.DPI), round(height * figures.DPI)


# ------------------------------------------------------------------ a smoke run end to end


def test_analyze_writes_every_png_at_its_size_and_logs_them_to_wandb(wandb_run):
    report = analyze_run(wandb_run, options=FAST)
    out = wandb_run / "analysis"
    assert report.out_dir == out and not report.skipped
    assert list(report.figures) == [
        "contexts_pca",
        "contexts_tsne",
        "probe_r2",
        "test_grid",
        "learning_curves",
    ]
    heads = 2  # Pendulum: mass and length, one head each; the projections add the concatenation
    panel_row = figures.PANEL + figures.TITLE_HEIGHT
    cell_w, cell_h = figures.HEATMAP_CELL
    margin_w, margin_h = figures.HEATMAP_MARGIN
    expected = {
        "contexts_pca": (heads + 1, px((heads + 1) * figures.PANEL + figures.LEGEND_WIDTH, panel_row)),
        "contexts_tsne": (heads + 1, px((heads + 1) * figures.PANEL + figures.LEGEND_WIDTH, panel_row)),
        "probe_r2": (
            2,
            px(2 * (margin_w + 2 * cell_w) + figures.COLORBAR_WIDTH, margin_h + (heads + 1) * cell_h),
        ),
        # return, 1-step and k-step MSE over the 4 x 4 test grid of (mass, length): one row of panels
        "test_grid": (3, px(3 * figures.GRID_PANEL[0], figures.GRID_PANEL[1] + figures.TITLE_HEIGHT)),
        "learning_curves": (3, px(3 * figures.PANEL, panel_row)),
    }
    for name, (panels, size) in expected.items():
        written = report.figures[name]
        assert written.path == out / f"{name}.png" and written.path.stat().st_size > 3_000, name
        assert written.panels == panels, name
        assert written.size == size == png_size(written.path), name
    # every test setting of the grid got a cell; train and test episodes were both collected
    assert sorted(s.setting_id for s in report.scores if s.split == "test") == list(range(121, 137))
    assert sum(s.split == "train" for s in report.scores) == 3
    assert report.probes is not None and report.probes.rows == ("head 0", "head 1", "all heads")
    numbers = json.loads((out / "analysis.json").read_text())  # the numbers behind the figures
    assert len(numbers["settings"]) == 19 and numbers["probes"]["rows"] == ["head 0", "head 1", "all heads"]
    assert numbers["figures"]["probe_r2"]["size"] == [*expected["probe_r2"][1]]
    # the images went into the run's own wandb run: a second offline folder with the run's id
    run_id = (wandb_run / "wandb_run_id").read_text().strip()
    folders = sorted(wandb_run.glob(f"wandb/offline-run-*-{run_id}"))
    assert len(folders) == 2 and f"to run {run_id}" in report.wandb
    images = list(folders[-1].glob("files/media/images/**/*.png"))
    assert len(images) == 5, images
    (records,) = folders[-1].glob("run-*.wandb")
    assert b"analysis/contexts_pca" in records.read_bytes()


def test_a_run_without_context_writes_what_it_can_and_says_what_it_skipped(none_run, tmp_path, capsys):
    out = tmp_path / "figures"
    main(
        [
            str(none_run),
            "--out",
            str(out),
            "--episodes-per-setting",
            "1",
            "--train-settings",
            "2",
            "--no-progress",
        ]
    )
    printed = capsys.readouterr().out.splitlines()
    assert sorted(p.name for p in out.iterdir()) == ["analysis.json", "learning_curves.png", "test_grid.png"]
    assert json.loads((out / "analysis.json").read_text())["probes"] is None
    assert (
        "skipped contexts_pca.png, contexts_tsne.png, probe_r2.png: none has no context encoder "
        "(no context to project or probe)" in printed
    )
    assert (
        printed[-1] == "wandb: skipped: the run has no wandb run (its logger had wandb off, e.g. logger=csv)"
    )
    assert any(line.startswith(f"wrote {out / 'test_grid.png'} (1020x350 px, 3 panels)") for line in printed)


def test_no_tsne_and_no_wandb_skip_with_a_message(wandb_run, tmp_path, capsys):
    main([str(wandb_run), "--out", str(tmp_path), "--no-tsne", "--no-wandb", "--policy", "random",
          "--episodes-per-setting", "1", "--train-settings", "2", "--test-settings", "2", "--stride", "1",
          "--no-progress"])  # fmt: skip
    printed = capsys.readouterr().out.splitlines()
    assert "skipped contexts_tsne.png: --no-tsne" in printed and printed[-1] == "wandb: skipped (--no-wandb)"
    assert not (tmp_path / "contexts_tsne.png").exists() and (tmp_path / "contexts_pca.png").is_file()


def test_a_ppo_run_gets_its_frozen_encoders_contexts_and_its_returns(ppo_run):
    report = analyze_run(ppo_run, options=FAST)
    assert list(report.figures) == list(FIGURES) and report.probes is not None
    # no model: the grid and the curves show the return only, one panel each
    assert report.figures["test_grid"].panels == report.figures["learning_curves"].panels == 1
    assert report.figures["contexts_pca"].panels == 3
    assert all(math.isnan(s.one_step_mse) for s in report.scores)
    assert "PPO" in report.run and report.run.startswith("ppo+domino on domino_envs/Pendulum-m-l-v0")


# ------------------------------------------------------------------ bad input: one line, before any work


def bad(argv: list[str]) -> str:
    with pytest.raises(SystemExit) as raised:
        main(argv)
    message = str(raised.value)
    assert message.startswith("error: ") and "\n" not in message
    return message


def test_bad_input_gets_a_one_line_error_naming_the_value(wandb_run, tmp_path):
    missing = tmp_path / "nowhere"
    assert bad([str(missing)]) == f"error: run directory {missing} does not exist"
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    assert f"{a_file} is not a directory" in bad([str(a_file)])
    assert f"{tmp_path} is not a torchrl_domino run directory: no .hydra/config.yaml" in bad([str(tmp_path)])
    no_checkpoint = tmp_path / "no_checkpoint"
    shutil.copytree(wandb_run / ".hydra", no_checkpoint / ".hydra")
    assert f"{no_checkpoint} has no checkpoint at {no_checkpoint}/checkpoints/last.pt" in bad(
        [str(no_checkpoint)]
    )
    (no_checkpoint / "checkpoints").mkdir()
    (no_checkpoint / "checkpoints" / "last.pt").write_bytes(b"not a checkpoint")
    corrupt = bad([str(no_checkpoint)])  # one line that names the file (training/run/checkpoint.py's wording)
    assert str(no_checkpoint / "checkpoints" / "last.pt") in corrupt and "unreadable" in corrupt
    out = tmp_path / "out"
    assert bad([str(wandb_run), "--episodes-per-setting", "0", "--out", str(out)]) == (
        "error: --episodes-per-setting=0 must be a positive int"
    )
    assert bad([str(wandb_run), "--train-settings", "-2", "--out", str(out)]) == (
        "error: --train-settings=-2 must be a positive int (or all)"
    )
    assert (
        bad([str(wandb_run), "--out", str(a_file)]) == f"error: --out={a_file} exists and is not a directory"
    )
    assert not out.exists()  # nothing was started


# ------------------------------------------------------------------ known answers


def grid_points(head_of_mass: int = 0, heads: int = 3, dim: int = 4, episodes: int = 3) -> ContextPoints:
    """Contexts on Pendulum's train grid (5 x 5 of it) and 4 test settings: head ``head_of_mass`` is a
    random linear image of the mass, the last head of the length, the others noise."""
    generator = torch.Generator().manual_seed(0)
    train = [(m, length) for m in (0.75, 0.85, 1.0, 1.15, 1.25) for length in (0.75, 0.85, 1.0, 1.15, 1.25)]
    test = [(0.5, 0.5), (0.5, 1.5), (1.5, 0.5), (1.5, 1.5)]
    rows = [(i, s, split) for split, grid in (("train", train), ("test", test)) for i, s in enumerate(grid)]
    confounders = torch.tensor([s for _, s, _ in rows for _ in range(episodes * 10)])
    setting_ids = torch.tensor(
        [i + (100 if split == "test" else 0) for i, _, split in rows for _ in range(episodes * 10)]
    )
    is_test = torch.tensor([split == "test" for _, _, split in rows for _ in range(episodes * 10)])
    contexts = 0.01 * torch.randn(len(confounders), heads, dim, generator=generator)
    contexts[:, head_of_mass] += confounders[:, :1] * torch.randn(1, dim, generator=generator)
    contexts[:, -1] += confounders[:, 1:] * torch.randn(1, dim, generator=generator)
    episode = torch.arange(len(confounders)) // 10
    return ContextPoints(contexts, confounders, setting_ids, episode, is_test)


def test_probe_r2_is_one_on_the_matching_head_and_zero_on_noise():
    probes = probe_heads(grid_points(), ("mass", "length"))
    assert probes.rows == ("head 0", "head 1", "head 2", "all heads")
    for scores in (probes.unseen_train, probes.test):  # [rows, (mass, length)]
        assert scores[0, 0] > 0.99 and scores[2, 1] > 0.99  # head 0 reads the mass, head 2 the length
        assert scores[0, 1] < 0.1 and scores[2, 0] < 0.1  # and nothing of the other
        assert (scores[1] < 0.1).all()  # the noise head reads neither
        assert (scores[3] > 0.99).all()  # all heads together read both


def test_leaving_settings_out_does_not_reward_telling_settings_apart():
    """Contexts that are one random vector per setting (no relation to the confounder): a probe scored
    on other episodes of the same settings looks good; left-out settings show it reads nothing."""
    settings, per_setting = 8, 20  # fewer settings than context dimensions, as 8 settings and m = 10
    mass = torch.linspace(0.75, 1.25, settings).repeat_interleave(per_setting)[:, None]
    groups = torch.arange(settings).repeat_interleave(per_setting)
    first_half = (torch.arange(len(groups)) % per_setting) < per_setting // 2
    by_episodes, by_settings = [], []
    for seed in range(5):
        generator = torch.Generator().manual_seed(seed)
        noise = 0.01 * torch.randn(len(groups), 10, generator=generator)
        contexts = torch.randn(settings, 10, generator=generator)[groups] + noise
        train_x, train_y = contexts[first_half], mass[first_half]
        by_episodes.append(float(ridge_r2(train_x, train_y, contexts[~first_half], mass[~first_half])[0]))
        by_settings.append(float(leave_one_group_out_r2(contexts, mass, groups)[0]))
    assert min(by_episodes) > 0.95 and max(by_settings) < 0.2 and sum(by_settings) / len(by_settings) < 0
    assert torch.isnan(leave_one_group_out_r2(contexts, mass, torch.zeros_like(groups))).all()  # one group
    assert torch.isnan(ridge_r2(contexts, torch.ones_like(mass), contexts, torch.ones_like(mass))).all()


def test_pca_of_points_on_a_line_is_the_line():
    rng = np.random.default_rng(0)
    t = np.linspace(-1, 1, 50)
    points = np.outer(t, rng.normal(size=10)) + rng.normal(size=10)
    projection = pca_2d(points)
    assert projection.points.shape == (50, 2) and projection.explained[0] > 0.999
    assert abs(np.corrcoef(projection.points[:, 0], t)[0, 1]) > 0.999
    assert np.abs(projection.points[:, 1]).max() < 1e-6


def test_tsne_keeps_well_separated_clusters_apart():
    rng = np.random.default_rng(0)
    features = np.concatenate([rng.normal(0, 1, (40, 10)), rng.normal(20, 1, (40, 10))])
    points = tsne_2d(features, seed=0).points
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    label = np.repeat([0, 1], 40)
    same = label[:, None] == label[None]
    assert distances[~same].min() > distances[same].max()


def test_projection_figures_have_one_panel_per_head_plus_all_heads():
    points = grid_points(heads=3)
    projections = [(label, pca_2d(x)) for label, x in head_features(points.contexts)]
    labels = {int(i): f"setting {int(i)}" for i in points.setting_ids.unique()}
    figure = figures.plot_projections(
        projections, points.setting_ids.numpy(), points.is_test.numpy(), labels, "synthetic"
    )
    assert [ax.get_title() for ax in figures.panel_axes(figure)] == [
        "head 0",
        "head 1",
        "head 2",
        "all heads",
    ]
    assert figures.figure_pixels(figure) == px(4 * figures.PANEL + figures.LEGEND_WIDTH, figures.PANEL + 0.5)
    one_head = head_features(points.contexts[:, :1])
    assert [label for label, _ in one_head] == ["head 0"]  # one context vector: no concatenation panel


def test_the_projected_settings_cover_the_corners_of_the_grid():
    values = (0.75, 0.85, 1.0, 1.15, 1.25)
    grid = torch.tensor([(m, d) for m in values for d in values])  # mass-major, as ConfounderSpace
    assert spread_settings(grid, 5) == [0, 4, 12, 20, 24]  # the centre and the four corners
    assert spread_settings(grid, 30) == list(range(25))
    assert spread_settings(grid, 0) == []
    points = grid_points()  # 25 train settings, 4 test settings
    shown = projection_subset(points, 6)
    assert points.setting_ids[shown & ~points.is_test].unique().tolist() == [0, 4, 12]  # centre, 2 corners
    assert points.is_test[shown].sum() == points.is_test.sum() * 3 / 4  # 3 of the 4 test settings


def test_the_grid_gets_a_row_of_panels_per_value_of_a_third_confounder():
    scores = [
        SettingScore(
            "test",
            i,
            {"mass": m, "damping": d, "crippled_joint": j},
            1,
            -float(i),
            0.1 * (i + 1),
            float("nan"),
        )
        for i, (m, d, j) in enumerate((m, d, j) for m in (0.4, 1.6) for d in (0.5, 1.5) for j in (4, 5))
    ]
    figure = figures.plot_setting_grid(scores, ("mass", "damping", "crippled_joint"), 5, "synthetic")
    names = [ax.get_label() for ax in figures.panel_axes(figure)]
    # the k-step MSE is NaN everywhere (left out); return and 1-step MSE for joint 4 and joint 5
    assert sorted(names) == sorted(
        f"panel:{metric}:crippled_joint {j}" for metric in ("episode_return", "one_step_mse") for j in (4, 5)
    )


def test_cross_scoring_scores_one_set_of_episodes_with_every_runs_model(wandb_run, none_run):
    """benchmarks/cross_score.py: each acting run's episodes are scored by both models, the episodes'
    return does not depend on the model, and a run's own score on its episodes is setting_scores'."""
    from torchrl_domino.analysis.collecting import choose_settings, collect_episodes, setting_scores
    from torchrl_domino.analysis.cross_score import cross_scores
    from torchrl_domino.analysis.loading import load_run

    runs = {"domino": load_run(wandb_run), "none": load_run(none_run)}
    try:
        rows = cross_scores(runs, train_settings=2, test_settings=2, progress=False)
        assert {(r.episodes_of, r.model_of, r.split) for r in rows} == {
            (a, m, s) for a in runs for m in runs for s in ("train", "test")
        }
        by = {(r.episodes_of, r.model_of, r.split): r for r in rows}
        for actor in runs:
            for split in ("train", "test"):
                assert by[actor, "domino", split].episode_return == by[actor, "none", split].episode_return
                assert by[actor, "domino", split].settings == 2
                assert by[actor, "domino", split].one_step_mse != by[actor, "none", split].one_step_mse
        space = runs["domino"].info.confounder_space
        episodes = collect_episodes(
            runs["domino"], choose_settings(space, 2, 2), 1, policy="run", progress=False
        )
        own = [s for s in setting_scores(runs["domino"], episodes) if s.split == "test"]
        assert math.isclose(
            by["domino", "domino", "test"].multi_step_mse,
            sum(s.multi_step_mse for s in own) / len(own),
            rel_tol=1e-6,
        )
    finally:
        for run in runs.values():
            run.close()


def test_cross_score_out_records_what_made_its_rows(none_run, tmp_path, run_benchmark):
    """benchmarks/cross_score.py --out: the JSON holds the rows beside the runs, settings, seed,
    planner overrides and machine that made them, so a saved file can be traced to its command."""
    out = tmp_path / "scores.json"
    flags = "--policy random --train-settings 1 --test-settings 1 --seed 3 --planner population=12"
    run_benchmark("cross_score", [str(none_run), *flags.split(), "--no-progress", "--out", str(out)])
    record = json.loads(out.read_text())
    assert {k: record[k] for k in ("run_dirs", "policy", "train_settings", "test_settings", "seed")} == {
        "run_dirs": [str(none_run)],
        "policy": "random",
        "train_settings": 1,
        "test_settings": 1,
        "seed": 3,
    }
    assert record["planner"] == {"population": 12}
    assert record["machine"]["cpu_capability"]
    assert {(r["model_of"], r["split"], r["settings"]) for r in record["rows"]} == {
        ("none", "train", 1),
        ("none", "test", 1),
    }
    # benchmarks/cross_run.py shares reads the file back, naming each model's method from its run's
    # summary; one method is no margin, which it says in a line.
    with pytest.raises(SystemExit, match=r"no 'oracle' model among the rows' methods \(none\)"):
        run_benchmark("cross_run", ["shares", str(out)])


def test_planner_overrides_replace_the_saved_planners_keys_and_name_a_bad_one(wandb_run, ppo_run):
    """benchmarks/cross_score.py --planner: the run acts with the trained model under other CEM settings."""
    from torchrl_domino.analysis.loading import load_run, planner_overrides

    planner = planner_overrides(["population=12", "num_elites=3", "iterations=2"])
    assert planner == {"population": 12, "num_elites": 3, "iterations": 2}
    run = load_run(wandb_run, planner)
    try:
        acting = run.trainer.planner
        assert (acting.population, acting.num_elites, acting.iterations) == (12, 3, 2)
    finally:
        run.close()
    with pytest.raises(AnalysisError, match=r"planner key 'populaton' is not in the run's planner; allowed:"):
        load_run(wandb_run, {"populaton": 12})
    with pytest.raises(
        AnalysisError, match=r"with planner overrides \{'num_elites': 500\}: num_elites=500 must"
    ):
        load_run(wandb_run, {"num_elites": 500})  # the planner's own check, through the override
    with pytest.raises(AnalysisError, match="is a PPO run; planner overrides need a model-based run"):
        load_run(ppo_run, {"population": 12})
    with pytest.raises(AnalysisError, match=r"planner override 'population' is not KEY=VALUE"):
        planner_overrides(["population"])


@pytest.fixture(scope="module")
def cheetah_run(tmp_path_factory, run_train) -> Path:
    """DOMINO on HalfCheetah-m-d (a MuJoCo env whose simulator restores from an observation), CSV only."""
    run_dir = tmp_path_factory.mktemp("analyze") / "cheetah"
    run_train(*SMOKE, "env=halfcheetah_m_d", "logger=csv", f"hydra.run.dir={run_dir}", timeout=600)
    return run_dir


def test_plan_ranking_replays_the_executed_plan_in_the_restored_simulator(cheetah_run, wandb_run):
    """analysis.plan_ranking: the simulator restored to an episode's state replays the actions the planner
    took there with the episode's own rewards, so the real returns the model's ranking is held to are
    the env's; the CEM plan comes first, and the summary's rank correlations and regrets are in range."""
    from torchrl_domino.analysis.collecting import choose_settings, collect_episodes
    from torchrl_domino.analysis.loading import load_run
    from torchrl_domino.analysis.plan_ranking import PlanCandidates, rank_plans, summarize

    run = load_run(cheetah_run)
    try:
        episodes = collect_episodes(
            run, choose_settings(run.info.confounder_space, 1, 1), 1, policy="run", progress=False
        )
        candidates = PlanCandidates(noise_stds=(0.3,), per_noise=3, num_random=2)
        rows = rank_plans(run, episodes, 2, (1, 3, 5), candidates, progress=False)
    finally:
        run.close()
    assert len(rows) == 4 and {r.split for r in rows} == {"train", "test"}
    rewards = episodes.rollout["next", "reward"].squeeze(-1)
    for row in rows:
        assert row.kinds == ("cem", "executed", "noise0.3", "noise0.3", "noise0.3", "random", "random")
        assert row.predicted.shape == row.real.shape == (3, 7)
        assert row.restore_error < 1e-4
        b = episodes.splits.index(row.split)
        recorded = [float(rewards[b, row.step : row.step + h].sum()) for h in row.horizons]
        assert np.allclose(row.real[:, 1], recorded, atol=1e-3)  # "executed", replayed
    for summary in summarize(rows):
        assert -1.0 <= summary.spearman <= 1.0 and summary.regret >= 0.0
        assert summary.best_real >= summary.cem_real
    with pytest.raises(AnalysisError, match="restores the simulator from an observation"):
        pendulum = load_run(wandb_run)
        try:
            episodes = collect_episodes(
                pendulum,
                {"train": choose_settings(pendulum.info.confounder_space, 1, 1)["train"]},
                1,
                progress=False,
            )
            rank_plans(pendulum, episodes, 1, (1,), progress=False)
        finally:
            pendulum.close()


def test_plan_ranking_script_writes_its_arguments_and_every_states_returns(
    cheetah_run, tmp_path, run_benchmark
):
    """benchmarks/plan_ranking.py --out: the summaries per split and horizon, each state's returns, and
    the arguments and machine that made them."""
    out = tmp_path / "ranking.json"
    flags = (
        "--train-settings 1 --test-settings 1 --states-per-episode 1 --horizons 2 5 --planner population=12"
    )
    run_benchmark("plan_ranking", [str(cheetah_run), *flags.split(), "--no-progress", "--out", str(out)])
    record = json.loads(out.read_text())
    assert record["planner"] == {"population": 12} and record["args"]["horizons"] == [2, 5]
    [(name, summaries)] = record["summaries"].items()
    assert [(s["split"], s["horizon"]) for s in summaries] == [
        ("train", 2),
        ("train", 5),
        ("test", 2),
        ("test", 5),
    ]
    assert len(record["states"][name]) == 2 and len(record["states"][name][0]["real"]) == 2
    # benchmarks/cross_run.py overestimate: the executed plan's predicted less real return at the
    # longest horizon, beside the run's last evaluation in its summary.
    from torchrl_domino.analysis.cross_run import overestimate_points

    points = overestimate_points(record, horizon=5)
    summary = json.loads((cheetah_run / "results.json").read_text())["history"][-1]["scalars"]
    for point, state in zip(points, record["states"][name], strict=True):
        column = state["kinds"].index("executed")
        assert point.split == state["split"] and point.method == "domino"
        assert point.overestimate == pytest.approx(state["predicted"][1][column] - state["real"][1][column])
        assert point.last_return == pytest.approx(summary[f"eval/{point.split}/return"])
