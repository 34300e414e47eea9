"""A short tour of the eight environments: one random-action episode of each under a sampled setting.

Run it with ``./run main`` (or ``python -m torchrl_domino.demo --split test --steps 200``). Every env
is built the way the recipes build it: ``GymEnv`` + ``ConfounderSampler`` + ``HistoryStack``, and the
table lists the sampled confounders, the stable ``setting_id``, the episode length and the return.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torchrl.envs import Compose, GymEnv, TransformedEnv
from tqdm import tqdm

from domino_envs import ENV_IDS, SPLITS, check_env_id
from torchrl_domino.transforms import ConfounderSampler, HistoryStack
from torchrl_domino.utils.checks import check_positive_ints


@dataclass(frozen=True)
class EpisodeSummary:
    env_id: str
    setting: dict[str, float]
    setting_id: int
    steps: int
    episode_return: float
    history_slots_filled: int


def make_env(env_id: str, split: str, max_steps: int, seed: int, history_len: int = 10):
    """``GymEnv(env_id)`` with a confounder sampler on ``split`` and a history stack."""
    base = GymEnv(check_env_id(env_id), max_episode_steps=max_steps)
    env = TransformedEnv(base, Compose(ConfounderSampler(split=split), HistoryStack(history_len)))
    env.set_seed(seed)
    return env


def run_episode(env_id: str, split: str, max_steps: int, seed: int) -> EpisodeSummary:
    """One episode with uniformly random actions (from the env's action spec)."""
    env = make_env(env_id, split, max_steps, seed)
    rollout = env.rollout(max_steps, break_when_any_done=True)
    space = env.transform[0].confounder_space
    values = rollout["confounders"][0].tolist()
    summary = EpisodeSummary(
        env_id=env_id,
        setting=dict(zip(space.names, values, strict=True)),
        setting_id=int(rollout["setting_id"][0]),
        steps=rollout.shape[0],
        episode_return=float(rollout["next", "reward"].sum()),
        history_slots_filled=int(rollout["next", "history_mask"][-1].sum()),
    )
    env.close()
    return summary


def format_table(rows: Sequence[EpisodeSummary]) -> str:
    header = f"{'env':<40} {'setting':<44} {'id':>4} {'steps':>5} {'return':>10} {'H':>3}"
    lines = [header, "-" * len(header)]
    for row in rows:
        setting = ", ".join(f"{k}={v:g}" for k, v in row.setting.items())
        lines.append(
            f"{row.env_id:<40} {setting:<44} {row.setting_id:>4} {row.steps:>5} "
            f"{row.episode_return:>10.2f} {row.history_slots_filled:>3}"
        )
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=SPLITS, default="test")
    parser.add_argument("--steps", type=int, default=200, help="episode cap per env (default 200)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs", nargs="+", default=list(ENV_IDS), metavar="ENV_ID")
    args = parser.parse_args(argv)
    try:
        check_positive_ints("--", steps=args.steps)
    except ValueError as err:
        parser.error(str(err))
    for env_id in args.envs:
        try:
            check_env_id(env_id)
        except ValueError as err:
            parser.error(str(err))
    return args


def main(argv: Sequence[str] | None = None) -> list[EpisodeSummary]:
    args = parse_args(argv)
    torch.manual_seed(args.seed)  # the random actions come from torch's generator
    start = time.perf_counter()
    # A different seed per env, so the envs (whose split sizes often match) show different settings.
    rows = [
        run_episode(env_id, args.split, args.steps, args.seed + index)
        for index, env_id in enumerate(
            tqdm(args.envs, desc=f"random episodes ({args.split} split)", unit="env")
        )
    ]
    print(format_table(rows))
    print(f"{len(rows)} envs in {time.perf_counter() - start:.1f} s")
    return rows


if __name__ == "__main__":
    main()
