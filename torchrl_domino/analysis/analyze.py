"""``python -m torchrl_domino.analysis.analyze <run_dir>``: what a run's context learned, in PNGs.

Loads the run's final checkpoint (the trainer its ``.hydra/config.yaml`` builds), collects held-out
episodes in train and test settings with the run's own policy, and writes into ``<run_dir>/analysis/``
(or ``--out``): ``contexts_pca.png`` and ``contexts_tsne.png`` (one panel per head), ``probe_r2.png``
(head × confounder probe R²), ``test_grid.png`` (return and prediction errors per test setting) and
``learning_curves.png``; then logs them to the run's offline wandb run, if it has one. See
docs/analysis.md.

Examples::

    python -m torchrl_domino.analysis.analyze runs/2025-01-01/12-00-00_domino_pendulum_m_l_s0
    python -m torchrl_domino.analysis.analyze <run_dir> --episodes-per-setting 4 --no-tsne --out /tmp/figures
    python -m torchrl_domino.analysis.analyze <run_dir> --policy random --no-wandb
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from torchrl_domino.analysis.loading import POLICIES, AnalysisError, check_run_dir
from torchrl_domino.analysis.pipeline import AnalysisOptions, analyze_run
from torchrl_domino.training.run.checkpoint import CheckpointError


def count_or_all(text: str) -> int | None:
    """Parse a settings-count argument: an int, or ``'all'`` (returned as ``None``)."""
    if text == "all":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an int or 'all'") from None


def parser() -> argparse.ArgumentParser:
    """The command line of ``python -m torchrl_domino.analysis.analyze``."""
    defaults = AnalysisOptions()
    p = argparse.ArgumentParser(
        prog="python -m torchrl_domino.analysis.analyze",
        description="Figures of a run's contexts, probes, per-setting errors and learning curves.",
    )
    p.add_argument("run_dir", help="a run directory written by python -m torchrl_domino.train")
    p.add_argument("--out", default=None, help="where the PNGs go (default: <run_dir>/analysis)")
    p.add_argument(
        "--episodes-per-setting",
        type=int,
        default=defaults.episodes_per_setting,
        help=f"held-out episodes per setting (default {defaults.episodes_per_setting})",
    )
    p.add_argument(
        "--train-settings",
        type=count_or_all,
        default=defaults.train_settings,
        help=f"train settings, spread over the grid, or 'all' (default {defaults.train_settings})",
    )
    p.add_argument(
        "--test-settings",
        type=count_or_all,
        default=defaults.test_settings,
        help="test settings or 'all' (default all)",
    )
    p.add_argument(
        "--projection-settings",
        type=int,
        default=defaults.projection_settings,
        help="settings drawn in the 2-D plots, half train, half test "
        f"(default {defaults.projection_settings})",
    )
    p.add_argument(
        "--stride",
        type=int,
        default=defaults.stride,
        help=f"a context every N steps (default {defaults.stride})",
    )
    p.add_argument(
        "--policy",
        choices=POLICIES,
        default=defaults.policy,
        help="run: the run's own CEM planner or PPO actor (default); random: uniform actions (faster)",
    )
    p.add_argument(
        "--seed", type=int, default=defaults.seed, help="initial states, policy, t-SNE (default 0)"
    )
    p.add_argument("--no-tsne", action="store_true", help="skip the t-SNE figure")
    p.add_argument("--no-wandb", action="store_true", help="do not log the PNGs to the run's wandb run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> None:
    """Parses ``argv``, checks every input (one-line errors, before any work), runs the analysis and
    prints what it wrote and skipped."""
    args = parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    options = AnalysisOptions(
        episodes_per_setting=args.episodes_per_setting,
        train_settings=args.train_settings,
        test_settings=args.test_settings,
        projection_settings=args.projection_settings,
        stride=args.stride,
        policy=args.policy,
        seed=args.seed,
        tsne=not args.no_tsne,
        wandb=not args.no_wandb,
        progress=not args.no_progress,
    )
    try:
        options.check()
        check_run_dir(args.run_dir)
        report = analyze_run(args.run_dir, args.out, options)
    except (AnalysisError, CheckpointError) as error:
        raise SystemExit(f"error: {error}") from None
    print("\n".join(report.lines()), flush=True)


if __name__ == "__main__":
    main()
