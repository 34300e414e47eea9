"""Learning curves of a sweep: train and test return against environment steps, one line per method.

Reads every ``<out>/<env>/<method>/seed<seed>/results.json`` a sweep (``reproduce_mb.py``,
``reproduce_ppo.py``) wrote, finished or not, and draws, for each env, the train-settings and the
test-settings return of every evaluation: the mean over seeds as a line, the range over seeds as a band.

    python benchmarks/plot_curves.py benchmarks/runs/ppo_paper docs/figures/ppo_paper_curves.png

Needs matplotlib: ``pip install ".[plots]"`` (the ``dev`` extra has it too).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from sweep import method_label

SPLITS = ("train", "test")


def load_curves(out: Path) -> dict[str, dict[str, list[tuple[np.ndarray, dict[str, np.ndarray]]]]]:
    """``{env: {method label: [(frames [T], {split: return [T]}) per seed]}}`` from the runs under ``out``.

    A run still going has no ``results.json`` yet; its checkpoint is not read, so it is left out.
    """
    curves: dict = defaultdict(lambda: defaultdict(list))
    for path in sorted(out.glob("*/*/seed*/results.json")):
        method, env = path.parent.parent.name, path.parent.parent.parent.name
        results = json.loads(path.read_text())
        history = results["history"]
        scalars = [entry["scalars"] for entry in history]
        frames = np.array([s["collect/frames"] for s in scalars])
        returns = {split: np.array([s[f"eval/{split}/return"] for s in scalars]) for split in SPLITS}
        curves[env][method_label(results["algo"], method)].append((frames, returns))
    if not curves:
        raise SystemExit(f"error: no finished run (results.json) under {out}")
    return curves


def method_colours(curves) -> dict[str, str]:
    """One matplotlib colour per method label, the same in every panel: an env that lacks a method
    (not run yet) must not shift the colours of the others."""
    methods = sorted({method for by_method in curves.values() for method in by_method})
    return {method: f"C{index % 10}" for index, method in enumerate(methods)}


def plot(curves, figure_path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")  # files only: no display on the machines this runs on
    import matplotlib.pyplot as plt

    envs = sorted(curves)
    colours = method_colours(curves)
    size = (5 * len(SPLITS), 3.4 * len(envs))
    figure, axes = plt.subplots(len(envs), len(SPLITS), figsize=size, squeeze=False)
    for row, env in enumerate(envs):
        for column, split in enumerate(SPLITS):
            axis = axes[row][column]
            for method, runs in sorted(curves[env].items()):
                # seeds evaluate at the same frames; a shorter (resumed, stopped) run cuts the curve
                length = min(len(frames) for frames, _ in runs)
                frames = runs[0][0][:length]
                values = np.stack([returns[split][:length] for _, returns in runs])
                label = f"{method} ({len(runs)} seed{'s' * (len(runs) > 1)})"
                colour = colours[method]
                axis.plot(frames, values.mean(0), label=label, color=colour)
                if len(runs) > 1:
                    axis.fill_between(frames, values.min(0), values.max(0), color=colour, alpha=0.2)
            axis.set_title(f"{env}: {split} settings")
            axis.set_xlabel("environment steps")
            axis.set_ylabel("return")
            axis.grid(alpha=0.3)
        axes[row][0].legend(fontsize="small")
    figure.suptitle(title)
    figure.tight_layout()
    figure_path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(figure_path, dpi=110)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the sweep's directory, e.g. benchmarks/runs/ppo_paper")
    parser.add_argument("figure", type=Path, help="where the PNG goes")
    parser.add_argument("--title", default=None, help="default: the sweep's directory name")
    args = parser.parse_args()
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise SystemExit('error: plot_curves.py needs matplotlib; pip install ".[plots]"') from None
    plot(load_curves(args.out), args.figure, args.title or args.out.name)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
