"""``analyze_run``: a run directory in, the analysis PNGs out (what ``python -m
torchrl_domino.analysis.analyze`` runs).

1. check the options and the directory (one-line errors, before any work);
2. rebuild the run from its config and load its final checkpoint (:func:`load_run`);
3. collect held-out episodes in fixed train and test settings with the run's own policy (one batched
   rollout, a tqdm bar);
4. write the figures (``FIGURES``), skipping those the run cannot have (no context encoder: no
   projections and no probes), and log them to the run's wandb run when it has one.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from torchrl_domino.analysis import figures
from torchrl_domino.analysis.collecting import (
    ContextPoints,
    SettingScore,
    choose_settings,
    collect_episodes,
    context_points,
    setting_scores,
)
from torchrl_domino.analysis.loading import POLICIES, AnalysisError, LoadedRun, check_run_dir, load_run
from torchrl_domino.analysis.probes import HeadProbes, probe_heads
from torchrl_domino.analysis.projections import head_features, pca_2d, tsne_2d
from torchrl_domino.analysis.wandb_images import log_images, wandb_run_id
from torchrl_domino.utils.checks import check_positive_ints

FIGURES = {
    "contexts_pca": "contexts in 2-D (PCA), one panel per head",
    "contexts_tsne": "contexts in 2-D (t-SNE), one panel per head",
    "probe_r2": "head × confounder linear-probe R²",
    "test_grid": "test settings on the confounder grid: return, 1-step and k-step prediction MSE",
    "learning_curves": "train vs test evaluations over training",
}
OUT_DIR = "analysis"
NUMBERS_FILE = "analysis.json"  # the numbers behind the figures, beside them


@dataclass(frozen=True)
class AnalysisOptions:
    """What ``analyze_run`` collects and draws.

    Args:
        episodes_per_setting: held-out episodes in each chosen setting.
        train_settings: train settings to collect in, spread over the grid (``None``: all of them).
        test_settings: test settings (``None``: all, so the test grid is complete).
        projection_settings: settings drawn in the 2-D plots (half train, half test, spread over the
            collected ones), so each keeps a colour of its own; probes and the grid use all of them.
        stride: every how many steps a context is taken (steps with a full history only).
        policy: ``"run"`` (the run's CEM planner or PPO actor) or ``"random"`` (uniform actions).
        seed: seeds the envs' initial states, the policy and t-SNE.
        tsne: draw the t-SNE figure (the slowest part after collection).
        wandb: log the PNGs to the run's wandb run, when it has one.
        progress: show the tqdm bar while collecting.
    """

    episodes_per_setting: int = 2
    train_settings: int | None = 16
    test_settings: int | None = None
    projection_settings: int = 10
    stride: int = 5
    policy: str = "run"
    seed: int = 0
    tsne: bool = True
    wandb: bool = True
    progress: bool = True

    def check(self) -> None:
        """One-line :class:`AnalysisError` for a value the analysis cannot use."""

        def options(*names: str) -> dict[str, object]:
            return {name.replace("_", "-"): getattr(self, name) for name in names}

        check_positive_ints(
            "--", error=AnalysisError, **options("episodes_per_setting", "projection_settings", "stride")
        )
        check_positive_ints(
            "--", or_none="(or all)", error=AnalysisError, **options("train_settings", "test_settings")
        )
        if self.policy not in POLICIES:
            raise AnalysisError(
                f"--policy={self.policy!r} is not allowed; choose one of {', '.join(POLICIES)}"
            )


@dataclass(frozen=True)
class WrittenFigure:
    """A PNG written: its path, pixel size and number of data panels."""

    path: Path
    size: tuple[int, int]
    panels: int


@dataclass
class AnalysisReport:
    """What ``analyze_run`` did: figures written, figures skipped (name → why), the numbers behind the
    probe and grid figures, and what happened with wandb."""

    run: str
    out_dir: Path
    figures: dict[str, WrittenFigure] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    probes: HeadProbes | None = None
    scores: list[SettingScore] = field(default_factory=list)
    episodes: int = 0
    wandb: str = ""
    seconds: float = 0.0

    def numbers(self) -> dict:
        """What :data:`NUMBERS_FILE` holds: per-setting scores, the probe matrices (NaN as ``null``),
        the figures and what was skipped."""

        def finite(value: float) -> float | None:
            return value if math.isfinite(value) else None

        probes = None
        if self.probes is not None:
            probes = {
                "names": list(self.probes.names),
                "rows": list(self.probes.rows),
                **{
                    key: [[finite(float(v)) for v in row] for row in getattr(self.probes, key).tolist()]
                    for key in ("unseen_train", "test")
                },
            }
        settings = []
        for score in self.scores:
            row = asdict(score)
            settings.append({k: finite(v) if isinstance(v, float) else v for k, v in row.items()})
        return {
            "run": self.run,
            "episodes": self.episodes,
            "settings": settings,
            "probes": probes,
            "figures": {
                name: {"path": str(f.path), "size": list(f.size), "panels": f.panels}
                for name, f in self.figures.items()
            },
            "skipped": self.skipped,
        }

    def lines(self) -> list[str]:
        """The report as printed by the CLI."""
        out = [f"analyzed {self.run}: {self.episodes} held-out episodes, {self.seconds:.0f} s"]
        for figure in self.figures.values():
            width, height = figure.size
            out.append(f"wrote {figure.path} ({width}x{height} px, {figure.panels} panels)")
        reasons: dict[str, list[str]] = {}
        for name, reason in self.skipped.items():
            reasons.setdefault(reason, []).append(f"{name}.png")
        for reason, names in reasons.items():
            out.append(f"skipped {', '.join(names)}: {reason}")
        out.append(f"numbers: {self.out_dir / NUMBERS_FILE}")
        out.append(f"wandb: {self.wandb}")
        return out


def spread_settings(values: torch.Tensor, count: int) -> list[int]:
    """Indices (ascending) of ``count`` rows of ``values`` ``[S, n]`` (one setting's confounders per
    row) that spread over the grid: the setting nearest the centre first, then, one at a time, the one
    farthest from all chosen so far (each confounder scaled to [0, 1]); so a few settings cover the
    extremes of every confounder, not one confounder's range at another's middle value."""
    if count <= 0:
        return []
    if count >= values.shape[0]:
        return list(range(values.shape[0]))
    values = values.double()
    low = values.min(0).values
    scaled = (values - low) / (values.max(0).values - low).clamp_min(1e-12)
    chosen = [int((scaled - scaled.mean(0)).norm(dim=1).argmin())]
    distance = (scaled - scaled[chosen[0]]).norm(dim=1)
    while len(chosen) < count:
        chosen.append(int(distance.argmax()))  # the first of equals: deterministic
        distance = torch.minimum(distance, (scaled - scaled[chosen[-1]]).norm(dim=1))
    return sorted(chosen)


def projection_subset(points: ContextPoints, count: int) -> torch.Tensor:
    """``[M]`` bool: the points of at most ``count`` settings, half of them train settings (rounded up;
    fewer if fewer were collected, the rest test settings), each split's spread over its collected
    settings (:func:`spread_settings`)."""
    chosen: list[int] = []
    budget = {"train": count - count // 2}
    for split, in_split in (("train", ~points.is_test), ("test", points.is_test)):
        ids = list(dict.fromkeys(points.setting_ids[in_split].tolist()))
        first = [int((points.setting_ids == i).nonzero()[0]) for i in ids]
        wanted = budget.get(split, count - len(chosen))
        chosen += [ids[i] for i in spread_settings(points.confounders[first], wanted)] if ids else []
    return torch.isin(points.setting_ids, torch.tensor(chosen, dtype=points.setting_ids.dtype))


def _write(report: AnalysisReport, name: str, figure) -> None:
    panels = len(figures.panel_axes(figure))
    path = report.out_dir / f"{name}.png"
    report.figures[name] = WrittenFigure(path, figures.save_figure(figure, path), panels)


def _title(run: LoadedRun) -> str:
    return f"{run.method}, {run.info.env_id.removeprefix('domino_envs/')}"


def _context_figures(
    report: AnalysisReport,
    run: LoadedRun,
    points: ContextPoints,
    labels: dict[int, str],
    options: AnalysisOptions,
) -> None:
    title = _title(run)
    report.probes = probe_heads(points, run.confounder_names)
    _write(report, "probe_r2", figures.plot_probe_heatmap(report.probes, title))
    shown = projection_subset(points, options.projection_settings)
    features = head_features(points.contexts[shown])
    setting_ids = points.setting_ids[shown].numpy()
    is_test = points.is_test[shown].numpy()
    if len(setting_ids) < 4:
        reason = (
            f"only {len(setting_ids)} contexts with a full history; lower --stride or use longer episodes"
        )
        report.skipped["contexts_pca"] = report.skipped["contexts_tsne"] = reason
        return
    pca = [(label, pca_2d(x)) for label, x in features]
    _write(report, "contexts_pca", figures.plot_projections(pca, setting_ids, is_test, labels, title, "PCA"))
    if not options.tsne:
        report.skipped["contexts_tsne"] = "--no-tsne"
        return
    tsne = [(label, tsne_2d(x, seed=options.seed)) for label, x in features]
    _write(
        report, "contexts_tsne", figures.plot_projections(tsne, setting_ids, is_test, labels, title, "t-SNE")
    )


def _log_to_wandb(report: AnalysisReport, run: LoadedRun, options: AnalysisOptions) -> None:
    if not options.wandb:
        report.wandb = "skipped (--no-wandb)"
        return
    if wandb_run_id(run.run_dir) is None:
        why = "its logger had wandb off, e.g. logger=csv" if not run.wandb_enabled else "no wandb_run_id file"
        report.wandb = f"skipped: the run has no wandb run ({why})"
        return
    if not report.figures:
        report.wandb = "skipped: no figure was written"
        return
    step = run.last_step() + 1
    run_id, folders = log_images(
        run.run_dir, {name: f.path for name, f in report.figures.items()}, step=step, cfg=run.cfg
    )
    report.wandb = (
        f"logged {len(report.figures)} images as analysis/<name> at step {step} to run {run_id} "
        f"({folders[-1] if folders else run.run_dir / 'wandb'}); upload with: wandb sync "
        f"{run.run_dir / 'wandb'}/offline-run-*-{run_id}"
    )


def analyze_run(
    run_dir: str | Path, out_dir: str | Path | None = None, options: AnalysisOptions | None = None
) -> AnalysisReport:
    """Writes the analysis PNGs of the run in ``run_dir`` into ``out_dir`` (default
    ``<run_dir>/analysis``) and returns what it did; see the module doc and ``docs/analysis.md``.

    Raises :class:`AnalysisError` or :class:`~torchrl_domino.training.CheckpointError` (one line, naming
    the value) before any work for bad options, a directory that is not a run, or no checkpoint.
    Logging to wandb ends the process's wandb runs (``wandb.teardown``) once the images are written.
    """
    start = time.perf_counter()
    options = options or AnalysisOptions()
    options.check()
    path = check_run_dir(run_dir)
    out = Path(out_dir).expanduser().resolve() if out_dir is not None else path / OUT_DIR
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"--out={out_dir} exists and is not a directory")
    run = load_run(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        report = AnalysisReport(run.describe(), out)
        settings = choose_settings(run.info.confounder_space, options.train_settings, options.test_settings)
        episodes = collect_episodes(
            run, settings, options.episodes_per_setting, options.seed, options.policy, options.progress
        )
        report.episodes = len(episodes.splits)
        report.scores = setting_scores(run, episodes)
        labels = {s.setting_id: figures.setting_label(s.confounders) for s in report.scores}
        test_scores = [s for s in report.scores if s.split == "test"]
        title = _title(run)
        if test_scores:
            grid = figures.plot_setting_grid(test_scores, run.confounder_names, run.prediction_horizon, title)
            _write(report, "test_grid", grid)
        else:
            report.skipped["test_grid"] = "no test settings collected"
        if run.context_encoder is None:
            reason = f"{run.method} has no context encoder (no context to project or probe)"
            for name in ("contexts_pca", "contexts_tsne", "probe_r2"):
                report.skipped[name] = reason
        else:
            points = context_points(run.context_encoder, episodes, options.stride)
            _context_figures(report, run, points, labels, options)
        if run.history and figures.curve_panels(run.history):
            horizon = run.prediction_horizon
            _write(report, "learning_curves", figures.plot_learning_curves(run.history, horizon, title))
        else:
            report.skipped["learning_curves"] = "the run's history holds no evaluation yet"
        report.figures = {name: report.figures[name] for name in FIGURES if name in report.figures}
        (out / NUMBERS_FILE).write_text(
            json.dumps({**report.numbers(), "options": asdict(options)}, indent=1)
        )
        _log_to_wandb(report, run, options)
    finally:
        run.close()
    report.seconds = time.perf_counter() - start
    return report
