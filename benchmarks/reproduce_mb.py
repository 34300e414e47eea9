"""Model-based reproduction at the ``cpu`` budget: DOMINO vs MINO vs T-MCL vs no-context.

Runs ``python -m torchrl_domino.train recipe=mb_<method> env=<env> budget=cpu seed=<seed>`` for every
combination (seeds outermost, so a partial sweep still compares every method), one run at a time, each
in ``<out>/<env>/<method>/seed<seed>``. A run whose ``results.json`` exists is not run again, so the
sweep resumes where it stopped; a killed run resumes from its own checkpoint. Then it prints the
mean ± std (over seeds) of the last evaluation's test and train return and prediction errors, with the
wall-clock time per run, as a markdown table (also written to ``<out>/table.md``).

    python benchmarks/reproduce_mb.py                       # the full sweep (hours on 2 cores)
    python benchmarks/reproduce_mb.py --envs pendulum_m_l --seeds 0 --methods domino none
    python benchmarks/reproduce_mb.py --table-only          # aggregate what has finished
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

METHODS = ("domino", "mino", "tmcl", "none")
ENVS = ("pendulum_m_l", "halfcheetah_m_d")
SEEDS = (0, 1, 2)
METRICS = (
    ("test", "return"),
    ("test", "one_step_mse"),
    ("test", "multi_step_mse"),
    ("train", "return"),
)


def run_dir(out: Path, env: str, method: str, seed: int) -> Path:
    return out / env / method / f"seed{seed}"


def command(directory: Path, env: str, method: str, seed: int, extra: list[str]) -> list[str]:
    if (directory / "checkpoints" / "last.pt").is_file():
        return [sys.executable, "-m", "torchrl_domino.train", f"resume={directory}"]
    return [
        sys.executable,
        "-m",
        "torchrl_domino.train",
        f"recipe=mb_{method}",
        f"env={env}",
        "budget=cpu",
        f"seed={seed}",
        "logger=csv",
        "progress=false",
        f"hydra.run.dir={directory}",
        *extra,
    ]


def run_all(out: Path, envs, methods, seeds, extra: list[str]) -> None:
    todo = [
        (env, method, seed)
        for seed in seeds
        for env in envs
        for method in methods
        if not (run_dir(out, env, method, seed) / "results.json").is_file()
    ]
    for index, (env, method, seed) in enumerate(todo, 1):
        directory = run_dir(out, env, method, seed)
        directory.mkdir(parents=True, exist_ok=True)
        print(f"[{index}/{len(todo)}] {env} {method} seed {seed}", flush=True)
        start = time.perf_counter()
        with (directory.parent / f"seed{seed}.log").open("a") as log:
            done = subprocess.run(command(directory, env, method, seed, extra), stdout=log, stderr=log)
        if done.returncode != 0:
            log_path = directory.parent / f"seed{seed}.log"
            print(f"  failed (exit {done.returncode}); see {log_path}", flush=True)
            continue
        print(f"  done in {time.perf_counter() - start:.0f} s", flush=True)


def final_metrics(results: dict) -> dict[str, float]:
    scalars = results["history"][-1]["scalars"]
    values = {f"{split}/{name}": scalars[f"eval/{split}/{name}"] for split, name in METRICS}
    values["seconds"] = results["seconds"]
    return values


def mean_std(values: list[float]) -> str:
    if len(values) == 1:
        return f"{values[0]:.4g}"
    return f"{statistics.mean(values):.4g} ± {statistics.stdev(values):.2g}"


def table(out: Path, envs, methods, seeds) -> str:
    header = (
        "| env | method | seeds | test return | test 1-step MSE | test 5-step MSE | train return | s/run |"
    )
    lines = [header, "|---|---|---|---|---|---|---|---|"]
    for env in envs:
        for method in methods:
            runs = [
                final_metrics(json.loads(path.read_text()))
                for seed in seeds
                if (path := run_dir(out, env, method, seed) / "results.json").is_file()
            ]
            if not runs:
                continue
            cells = [mean_std([r[f"{s}/{n}"] for r in runs]) for s, n in METRICS]
            seconds = statistics.mean(r["seconds"] for r in runs)
            lines.append(f"| {env} | {method} | {len(runs)} | {' | '.join(cells)} | {seconds:.0f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/runs/mb_cpu"))
    parser.add_argument("--envs", nargs="+", default=list(ENVS))
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("overrides", nargs="*", help="extra overrides for every run (loss.cross_floor=0.0)")
    args = parser.parse_args()
    if not args.table_only:
        run_all(args.out, args.envs, args.methods, args.seeds, args.overrides)
    text = table(args.out, args.envs, args.methods, args.seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
