"""A resumable sweep of ``python -m torchrl_domino.train`` runs, and the mean ± std table over seeds.

The reproduction scripts (``reproduce_mb.py``, ``reproduce_ppo.py``) are presets of :class:`Sweep`: which
recipe family, which budget, which metrics go in the table. Each run lives in
``<out>/<env>/<method>/seed<seed>``, its log beside it in ``seed<seed>.log``. A run whose ``results.json``
exists is not run again, and a run with a checkpoint but no results resumes from it, so a stopped
sweep goes on where it stopped. Seeds are outermost, so a partial sweep still compares every method.

Each finished run's ``results.json`` (its overrides, source commit, evaluation history and wall-clock;
no checkpoint, no log) is copied to ``results/<sweep>/<env>/<method>/seed<seed>.json``, which is
committed: a run found there is not run again, on any machine, and the table is built from those files.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from torchrl_domino.training import checkpoint_path

RESULTS = Path(__file__).resolve().parents[1] / "results"

LABELS = {
    "domino": "DOMINO",
    "mino": "MINO",
    "tmcl": "T-MCL",
    "cadm": "CaDM",
    "none": "no context",
    "oracle": "oracle (true confounders)",
}


def method_label(algo: str, method: str) -> str:
    """The paper's name of a recipe: ``mb`` + ``tmcl`` is "T-MCL", ``ppo`` + ``none`` is "plain PPO"."""
    if algo == "ppo":
        return "plain PPO" if method == "none" else f"PPO+{LABELS.get(method, method)}"
    return LABELS.get(method, method)


@dataclass(frozen=True)
class Metric:
    """One column of the table: ``eval/<split>/<name>``, averaged over a run's last ``last`` evaluations.

    ``last > 1`` smooths a single evaluation episode per setting: PPO's returns move by ±100 between
    evaluations 10k steps apart.
    """

    split: str
    name: str
    header: str
    last: int = 1


@dataclass(frozen=True)
class Sweep:
    """The runs ``recipe=<algo>_<method> env=<env> budget=<budget> seed=<seed>`` and their table.

    Args:
        algo: the recipe family, ``mb`` or ``ppo``.
        budget: the default budget group option.
        methods, envs, seeds: the default grid.
        metrics: the table's columns.
    """

    algo: str
    budget: str
    methods: tuple[str, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    metrics: tuple[Metric, ...]

    def run_dir(self, out: Path, env: str, method: str, seed: int) -> Path:
        return out / env / method / f"seed{seed}"

    def summary_path(self, committed: Path, env: str, method: str, seed: int) -> Path:
        """The committed copy of a finished run's ``results.json``."""
        return committed / env / method / f"seed{seed}.json"

    def finished(self, out: Path, committed: Path, env: str, method: str, seed: int) -> Path | None:
        """The run's summary, committed or in its run directory (copied to ``committed`` then)."""
        summary = self.summary_path(committed, env, method, seed)
        if summary.is_file():
            return summary
        results = self.run_dir(out, env, method, seed) / "results.json"
        if not results.is_file():
            return None
        summary.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(results, summary)
        return summary

    def command(self, directory: Path, env: str, method: str, seed: int, budget: str, extra: Sequence[str]):
        train = [sys.executable, "-m", "torchrl_domino.train"]
        if checkpoint_path(directory).is_file():
            return [*train, f"resume={directory}"]
        return [
            *train,
            f"recipe={self.algo}_{method}",
            f"env={env}",
            f"budget={budget}",
            f"seed={seed}",
            "logger=csv",
            "progress=false",
            f"hydra.run.dir={directory}",
            *extra,
        ]

    def pending(self, out: Path, committed: Path, envs, methods, seeds) -> list[tuple[str, str, int]]:
        return [
            (env, method, seed)
            for seed in seeds
            for env in envs
            for method in methods
            if self.finished(out, committed, env, method, seed) is None
        ]

    def run_all(
        self, out: Path, committed: Path, envs, methods, seeds, budget: str, extra: Sequence[str], jobs: int
    ) -> None:
        """Runs every pending combination, ``jobs`` at a time.

        With ``jobs > 1`` each run gets one torch thread (``OMP_NUM_THREADS=1``). On 2 cores two PPO runs
        side by side finish in 1.26× the time of one (they wait on the env workers more than they compute);
        two model-based runs, bound by the planner's arithmetic, are slower together than one after another.
        """
        todo = self.pending(out, committed, envs, methods, seeds)
        environment = dict(os.environ, OMP_NUM_THREADS="1") if jobs > 1 else None
        running: list[tuple[subprocess.Popen, str, float]] = []
        for index, (env, method, seed) in enumerate(todo, 1):
            while len(running) >= jobs:
                running = _reap(running)
            directory = self.run_dir(out, env, method, seed)
            directory.mkdir(parents=True, exist_ok=True)
            name = f"{env} {method} seed {seed}"
            print(f"[{index}/{len(todo)}] {name}", flush=True)
            log = (directory.parent / f"seed{seed}.log").open("a")
            command = self.command(directory, env, method, seed, budget, extra)
            process = subprocess.Popen(command, stdout=log, stderr=log, env=environment)
            log.close()  # the child holds its own copy
            running.append((process, name, time.perf_counter()))
        while running:
            running = _reap(running)
        self.pending(out, committed, envs, methods, seeds)  # copies every finished run's summary

    def final_metrics(self, results: dict) -> dict[str, float]:
        values = {}
        for metric in self.metrics:
            evaluations = results["history"][-metric.last :]
            key = f"eval/{metric.split}/{metric.name}"
            values[metric.header] = statistics.mean(entry["scalars"][key] for entry in evaluations)
        values["seconds"] = results["seconds"]
        return values

    def table(self, out: Path, committed: Path, envs, methods, seeds) -> str:
        """A markdown table: mean ± std over the finished seeds of each (env, method)."""
        headers = [metric.header for metric in self.metrics]
        lines = [
            f"| env | method | seeds | {' | '.join(headers)} | s/run |",
            "|---|---|---|" + "---|" * (len(headers) + 1),
        ]
        for env in envs:
            for method in methods:
                runs = [
                    self.final_metrics(json.loads(path.read_text()))
                    for seed in seeds
                    if (path := self.finished(out, committed, env, method, seed)) is not None
                ]
                if not runs:
                    continue
                cells = [mean_std([run[header] for run in runs]) for header in headers]
                seconds = statistics.mean(run["seconds"] for run in runs)
                label = method_label(self.algo, method)
                lines.append(f"| {env} | {label} | {len(runs)} | {' | '.join(cells)} | {seconds:.0f} |")
        return "\n".join(lines)

    def main(self, description: str, argv: Sequence[str] | None = None) -> None:
        """The command line of a reproduction script."""
        parser = argparse.ArgumentParser(description=description)
        parser.add_argument("--budget", default=self.budget, help="budget group option (paper, cpu, smoke)")
        parser.add_argument("--out", type=Path, help="run directories; default: benchmarks/runs/<sweep>")
        parser.add_argument("--name", help="the sweep's name; default: <algo>_<budget>")
        parser.add_argument("--results", type=Path, default=RESULTS, help="the committed summaries' root")
        parser.add_argument("--envs", nargs="+", default=list(self.envs))
        parser.add_argument("--methods", nargs="+", default=list(self.methods))
        parser.add_argument("--seeds", nargs="+", type=int, default=list(self.seeds))
        parser.add_argument("--jobs", type=int, default=1, help="runs side by side")
        parser.add_argument("--table-only", action="store_true", help="aggregate what has finished")
        parser.add_argument("overrides", nargs="*", help="overrides for every run: loss.cross_floor=0.0")
        args = parser.parse_args(argv)
        if args.jobs < 1:
            parser.error(f"--jobs must be at least 1, got {args.jobs}")
        name = args.name or f"{self.algo}_{args.budget}"
        out, committed = args.out or Path("benchmarks/runs") / name, args.results / name
        if not args.table_only:
            self.run_all(
                out, committed, args.envs, args.methods, args.seeds, args.budget, args.overrides, args.jobs
            )
        text = self.table(out, committed, args.envs, args.methods, args.seeds)
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text(text + "\n")
        print(text)


def _reap(running: list[tuple[subprocess.Popen, str, float]]) -> list[tuple[subprocess.Popen, str, float]]:
    """Waits until at least one run ends, reports it, and returns those still running."""
    while all(process.poll() is None for process, _, _ in running):
        time.sleep(1.0)
    still = []
    for process, name, start in running:
        if process.returncode is None:
            still.append((process, name, start))
        elif process.returncode == 0:
            print(f"  {name}: done in {time.perf_counter() - start:.0f} s", flush=True)
        else:
            print(f"  {name}: failed (exit {process.returncode}); see its seed log", flush=True)
    return still


def mean_std(values: list[float]) -> str:
    """``mean ± std`` over seeds; returns (|mean| ≥ 100) in whole numbers, small errors to 4 digits."""
    mean = statistics.mean(values)
    whole = abs(mean) >= 100
    text = f"{mean:.0f}" if whole else f"{mean:.4g}"
    if len(values) == 1:
        return text
    std = statistics.stdev(values)
    return f"{text} ± {std:.0f}" if whole else f"{text} ± {std:.2g}"
