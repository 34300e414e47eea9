"""Analysis of a finished run: what its context learned and what it is worth (``docs/analysis.md``).

``python -m torchrl_domino.analysis.analyze <run_dir>`` runs :func:`analyze_run`; the parts are usable alone:
:func:`load_run` (a run rebuilt from its directory), :func:`collect_episodes` / :func:`context_points` /
:func:`setting_scores` (held-out episodes and what is read off them), :func:`pca_2d` / :func:`tsne_2d`,
:func:`probe_heads`, and the plotting functions of :mod:`torchrl_domino.analysis.figures`.
"""

from torchrl_domino.analysis.collecting import (
    ContextPoints,
    Episodes,
    SettingScore,
    choose_settings,
    collect_episodes,
    context_points,
    setting_scores,
)
from torchrl_domino.analysis.loading import AnalysisError, LoadedRun, check_run_dir, load_run
from torchrl_domino.analysis.pipeline import (
    FIGURES,
    AnalysisOptions,
    AnalysisReport,
    WrittenFigure,
    analyze_run,
)
from torchrl_domino.analysis.probes import HeadProbes, probe_heads
from torchrl_domino.analysis.projections import Projection, head_features, pca_2d, tsne_2d

__all__ = [
    "FIGURES",
    "AnalysisError",
    "AnalysisOptions",
    "AnalysisReport",
    "ContextPoints",
    "Episodes",
    "HeadProbes",
    "LoadedRun",
    "Projection",
    "SettingScore",
    "WrittenFigure",
    "analyze_run",
    "check_run_dir",
    "choose_settings",
    "collect_episodes",
    "context_points",
    "head_features",
    "load_run",
    "pca_2d",
    "probe_heads",
    "setting_scores",
    "tsne_2d",
]
