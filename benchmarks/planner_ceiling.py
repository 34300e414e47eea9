"""The planner's ceiling: the model-based runs' CEM planning through the true simulator, per setting.

A learned model's planner earns at most what the same CEM earns with a perfect model. This script plays
one episode per evaluated setting of a domino MuJoCo env, each action the first of a CEM plan whose
candidates are scored by the real simulator: at every step the env's exact MuJoCo state is captured,
every candidate is played from it for the horizon and its env rewards summed until a termination
(:mod:`torchrl_domino.analysis.planner_ceiling`). The CEM is the project's ``cem_optimize`` with
``ContextCEMPlanner``'s warm start, at ``--budget``'s sizes (default ``paper``) unless overridden, in
that budget's physics (``env.mass_scales``) and evaluation episode length; the settings are those
a model-based run's final evaluation plays (``algo.eval_train_settings`` spread over the train grid, every
test setting: ``evaluation_plan``), ``--settings interim`` the interim evaluations' (2 + 4).

    python benchmarks/planner_ceiling.py --env halfcheetah_m_d --episode-len 10     # time it first
    python benchmarks/planner_ceiling.py --env halfcheetah_m_d --seed 0             # 8 + 16 settings: ~1.3 h
    python benchmarks/planner_ceiling.py --env ant_m_d --train-settings 2 --test-settings 4 --population 400

It prints a row per setting (return, return per step, seconds) and each split's mean return per step
last, with the seconds per step and what full episodes would cost. ``--out`` (default
``results/planner_ceiling/<budget>/<env>/seed<k>.json``) keeps the rows beside the CEM sizes, settings,
machine and commit. One step costs ``iterations × population × horizon`` simulated env steps (30,000 at
the paper's sizes); ``--scorer rollout`` (the default on the domino envs) plays them with
``mujoco.rollout`` on ``--threads`` threads, ``--scorer step`` through ``env.step``: the same numbers,
bit for bit.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

from hydra.utils import instantiate
from omegaconf import OmegaConf

import domino_envs
from torchrl_domino.analysis.analyze import count_or_all
from torchrl_domino.analysis.collecting import choose_settings
from torchrl_domino.analysis.loading import AnalysisError
from torchrl_domino.analysis.planner_ceiling import (
    CEMSettings,
    budget_config,
    ceiling_episode,
    make_mujoco_env,
)
from torchrl_domino.analysis.simulator import SCORERS, rollout_scorable
from torchrl_domino.training.config.checks import group_options
from torchrl_domino.training.config.groups import RECIPES_DIR
from torchrl_domino.training.model_based.budget import evaluation_plan
from torchrl_domino.training.run.provenance import source_commit
from torchrl_domino.utils.checks import check_positive_ints
from torchrl_domino.utils.machine import machine_header, machine_info

ROOT = Path(__file__).resolve().parents[1]
PLANS = ("final", "interim")
CEM_OPTIONS = ("horizon", "population", "num_elites", "iterations")
RECIPE = "recipe"  # a settings count left to the evaluation plan


@dataclass(frozen=True)
class CeilingRow:
    """One setting's episode (:class:`~torchrl_domino.analysis.planner_ceiling.CeilingEpisode`), named."""

    split: str
    setting_id: int
    confounders: dict[str, float]
    episode_return: float
    return_per_step: float
    seconds: float
    steps: int
    terminated: bool


def recipe_envs() -> dict[str, str]:
    """Recipe env name (``recipes/env/<name>.yaml``) -> its domino id, for the names that set one."""
    names = {}
    for name in group_options("env"):
        recipe = OmegaConf.to_container(OmegaConf.load(RECIPES_DIR / "env" / f"{name}.yaml"), resolve=False)
        env_id = recipe.get("env_id")
        if isinstance(env_id, str) and env_id in domino_envs.ENV_IDS:
            names[name] = env_id
    return names


def resolve_env(text: str) -> tuple[str, str]:
    """``(domino id, name for paths)`` of a recipe env name or a domino id; a one-line error otherwise."""
    names = recipe_envs()
    if text in names:
        return names[text], text
    if text in domino_envs.ENV_IDS:
        name = next((n for n, i in names.items() if i == text), text.split("/")[-1])
        return text, name
    raise AnalysisError(
        f"--env={text!r} is neither a recipe env name ({', '.join(names)}) nor a domino id "
        f"({', '.join(domino_envs.ENV_IDS)})"
    )


def evaluated_len(cfg) -> int:
    """The steps of a model-based run's evaluation episode: ``algo.eval_episode_len`` where a config has
    one set, else ``env.episode_len`` (200 at ``budget=paper``)."""
    return int(cfg.algo.get("eval_episode_len") or cfg.env.episode_len)


def chosen_settings(space, algo, plan: str, train: int | str | None, test: int | str | None) -> dict:
    """The settings per split of ``evaluation_plan``'s ``plan`` with the recipe's counts (``algo``), a
    split's count replaced by ``train`` / ``test`` where given (not :data:`RECIPE`)."""
    counts = {
        "eval_train_settings": algo.eval_train_settings,
        "eval_test_settings": algo.eval_test_settings,
        "interim_eval_train_settings": algo.interim_eval_train_settings,
        "interim_eval_test_settings": algo.interim_eval_test_settings,
    }
    for split, count in (("train", train), ("test", test)):
        if count != RECIPE:
            counts[f"eval_{split}_settings"] = counts[f"interim_eval_{split}_settings"] = count
    return evaluation_plan(partial(choose_settings, space), **counts)[plan]


def check_counts(space, env_id: str, train: int | str | None, test: int | str | None) -> None:
    for split, count in (("train", train), ("test", test)):
        if count == RECIPE:
            continue
        check_positive_ints("--", or_none="or all", error=AnalysisError, **{f"{split}-settings": count})
        size = len(space.settings(split))
        if count is not None and count > size:
            raise AnalysisError(
                f"--{split}-settings={count} is more than {env_id}'s {size} {split} settings; "
                f"give 1..{size} or all"
            )


def format_table(rows: Sequence[CeilingRow]) -> str:
    lines = [
        "| split | setting | confounders | return | return / step | steps | seconds |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        confounders = ", ".join(f"{k}={v:g}" for k, v in r.confounders.items())
        steps = f"{r.steps} (terminated)" if r.terminated else str(r.steps)
        lines.append(
            f"| {r.split} | {r.setting_id} | {confounders} | {r.episode_return:.1f} "
            f"| {r.return_per_step:.3f} | {steps} | {r.seconds:.1f} |"
        )
    return "\n".join(lines)


def split_means(rows: Sequence[CeilingRow]) -> dict[str, float]:
    splits = dict.fromkeys(r.split for r in rows)
    return {s: statistics.mean(r.return_per_step for r in rows if r.split == s) for s in splits}


def cost_lines(
    rows: Sequence[CeilingRow], cem: CEMSettings, full_len: int, plan_counts: dict[str, int]
) -> list[str]:
    """Seconds per step, and what ``full_len``-step episodes would cost at these CEM sizes: for these
    settings and for each evaluation plan's (``plan_counts``: plan -> settings)."""
    steps = sum(r.steps for r in rows)
    per_step = sum(r.seconds for r in rows) / steps
    simulated = cem.env_steps_per_step()
    episode = per_step * full_len
    return [
        f"{per_step:.3f} s per step ({steps} steps; {simulated} simulated env steps each, "
        f"{per_step / simulated * 1e6:.1f} µs per simulated step)",
        f"estimate at these sizes: a {full_len}-step episode {episode / 60:.1f} min; "
        f"these {len(rows)} settings {episode * len(rows) / 3600:.2f} h; "
        + "; ".join(
            f"the {plan} evaluation's {count} settings {episode * count / 3600:.2f} h"
            for plan, count in plan_counts.items()
        ),
    ]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="halfcheetah_m_d", help="a recipe env name or a domino id")
    p.add_argument(
        "--budget", default="paper", help="the model-based budget whose CEM, episodes and physics to use"
    )
    p.add_argument(
        "--settings", choices=PLANS, default="final", help="the final evaluation's settings or the interim's"
    )
    recipe = "default: the plan's, from algo=mb"  # absent: RECIPE
    p.add_argument(
        "--train-settings", type=count_or_all, default=argparse.SUPPRESS, help=f"N or all ({recipe})"
    )
    p.add_argument(
        "--test-settings", type=count_or_all, default=argparse.SUPPRESS, help=f"N or all ({recipe})"
    )
    p.add_argument("--episode-len", type=int, default=None, help="default: a paper run's evaluation's (200)")
    p.add_argument("--seed", type=int, default=0, help="initial state and CEM samples, the same per setting")
    for name in CEM_OPTIONS:
        p.add_argument(f"--{name.replace('_', '-')}", type=int, default=None, help="default: budget=paper's")
    p.add_argument("--scorer", choices=SCORERS, default="auto", help="auto: rollout where the env allows it")
    p.add_argument(
        "--threads",
        type=int,
        default=len(os.sched_getaffinity(0)),
        help="mujoco.rollout's (default: all cores)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="default: results/planner_ceiling/<env>/seed<k>.json"
    )
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> None:
    args = parser().parse_args(argv)
    train_count, test_count = (getattr(args, f"{split}_settings", RECIPE) for split in ("train", "test"))
    machine = machine_info()
    print(machine_header(machine))
    try:
        sizes = {name: getattr(args, name) for name in CEM_OPTIONS}
        given = {k.replace("_", "-"): v for k, v in sizes.items() if v is not None}
        check_positive_ints("--", error=AnalysisError, threads=args.threads, **given)
        if args.episode_len is not None:
            check_positive_ints("--", error=AnalysisError, **{"episode-len": args.episode_len})
        env_id, env_name = resolve_env(args.env)
        cfg = budget_config(args.budget, env_name)
        gym_kwargs = instantiate(cfg.env, env_id=env_id).gym_kwargs()  # the budget's physics
        probe = make_mujoco_env(env_id, gym_kwargs)
        space, scorable = probe.confounder_space, rollout_scorable(probe)
        probe.close()
        if args.scorer == "rollout" and not scorable:
            raise AnalysisError(f"--scorer=rollout needs a domino env's reward terms, which {env_id} lacks")
        check_counts(space, env_id, train_count, test_count)
        planner = cfg.planner
        cem = CEMSettings(
            **{name: sizes[name] if sizes[name] is not None else int(planner[name]) for name in CEM_OPTIONS},
            momentum=float(planner.momentum),
            init_var=float(planner.init_var),
        )
        if cem.num_elites > cem.population:
            raise AnalysisError(f"--num-elites={cem.num_elites} must be <= --population={cem.population}")
        cem.check()
        full_len = evaluated_len(cfg)
        episode_len = full_len if args.episode_len is None else args.episode_len
        settings = chosen_settings(space, cfg.algo, args.settings, train_count, test_count)
        plan_counts = {
            plan: sum(map(len, chosen_settings(space, cfg.algo, plan, RECIPE, RECIPE).values()))
            for plan in PLANS
        }
    except AnalysisError as error:
        raise SystemExit(f"error: {error}") from None
    scorer = args.scorer if args.scorer != "auto" else ("rollout" if scorable else "step")
    out = args.out or ROOT / "results" / "planner_ceiling" / args.budget / env_name / f"seed{args.seed}.json"
    jobs = [(split, s) for split in ("train", "test") for s in settings[split]]
    print(
        f"{env_id}: {len(settings['train'])} train + {len(settings['test'])} test settings, "
        f"{episode_len} steps, seed {args.seed}; CEM {asdict(cem)}; scorer {scorer}"
        + (f" on {args.threads} threads" if scorer == "rollout" else "")
    )
    rows = []
    start = time.perf_counter()
    for i, (split, setting) in enumerate(jobs):
        episode = ceiling_episode(
            env_id,
            setting,
            episode_len,
            cem,
            args.seed,
            scorer,
            args.threads,
            gym_kwargs,
            progress=not args.no_progress,
            description=f"{i + 1}/{len(jobs)} {split} " + " ".join(f"{k}={v:g}" for k, v in setting.items()),
        )
        rows.append(CeilingRow(split, space.setting_id(setting), dict(setting), **asdict(episode)))
    seconds = time.perf_counter() - start
    print(format_table(rows))
    means = split_means(rows)
    print(", ".join(f"{split} mean return / step {mean:.3f}" for split, mean in means.items()))
    for line in cost_lines(rows, cem, full_len, plan_counts):
        print(line)
    record = {
        "env": env_name,
        "env_id": env_id,
        "budget": args.budget,
        "gym_kwargs": gym_kwargs,
        "settings": args.settings,
        "train_settings": len(settings["train"]),
        "test_settings": len(settings["test"]),
        "episode_len": episode_len,
        "seed": args.seed,
        "cem": asdict(cem),
        "scorer": scorer,
        "threads": args.threads,
        "command": " ".join(
            ["python", "benchmarks/planner_ceiling.py", *(sys.argv[1:] if argv is None else argv)]
        ),
        "commit": source_commit(),
        "machine": machine,
        "seconds": seconds,
        "means": means,
        "rows": [asdict(r) for r in rows],
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=1))
    print(f"rows: {out}")


if __name__ == "__main__":
    main()
