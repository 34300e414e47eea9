"""What do ConfounderSampler + HistoryStack cost per env step? HalfCheetah, three ways, one run.

1. plain gymnasium: ``gym.make(id)`` stepped in a Python loop;
2. TorchRL ``GymEnv(id)``: ``env.rollout`` with a ``RandomPolicy``;
3. ``GymEnv(id)`` + ``ConfounderSampler`` + ``HistoryStack(10)``: the same ``env.rollout``.

Both TorchRL rollouts get an explicit policy, as collectors do. Without one, ``rollout`` calls
``TransformedEnv.rand_action``, which compares the full action specs of the transformed and base env on
every step because ``GymEnv`` overrides ``rand_action``: a cost real runs never pay.

The three run interleaved for ``--repeats`` rounds and each reports its median, so machine noise hits
them alike. The last line is ``overhead_ratio=<time per step of 3 / time per step of 2>``; the target is
≤ 1.3. Episodes are ``--episode-len`` steps long, so resets (where the sampler does its work) are
included at the rate the recipes see them.

    python benchmarks/env_overhead.py            # ~30 s on 2 cores
    python benchmarks/env_overhead.py --quick    # ~5 s
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs import Compose, GymEnv, TransformedEnv
from torchrl.envs.utils import RandomPolicy

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.transforms import ConfounderSampler, HistoryStack
from torchrl_domino.utils.machine import machine_header

ENV_ID = "domino_envs/HalfCheetah-m-d-v0"


def plain_gymnasium(steps: int, episode_len: int) -> Callable[[], float]:
    env = gym.make(ENV_ID, max_episode_steps=episode_len)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *env.action_space.shape))

    def run() -> float:
        env.reset()
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return time.perf_counter() - start

    return run


def torchrl_rollout(env: TransformedEnv | GymEnv, steps: int) -> Callable[[], float]:
    env.set_seed(0)
    policy = RandomPolicy(env.action_spec)

    def run() -> float:
        start = time.perf_counter()
        env.rollout(steps, policy, break_when_any_done=False)
        return time.perf_counter() - start

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per measurement")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--episode-len", type=int, default=200)
    parser.add_argument("--quick", action="store_true", help="500 steps x 3 repeats")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.repeats = 500, 3
    torch.set_num_threads(1)  # the env path is single-threaded; keep torch from spinning threads
    print(machine_header())

    gym_env = GymEnv(ENV_ID, max_episode_steps=args.episode_len)
    transformed = TransformedEnv(
        GymEnv(ENV_ID, max_episode_steps=args.episode_len),
        Compose(ConfounderSampler(split="train"), HistoryStack(history_len=10)),
    )
    # TransformedEnv with no transform: how much of the overhead is TorchRL's wrapper itself.
    empty = TransformedEnv(GymEnv(ENV_ID, max_episode_steps=args.episode_len), Compose())
    contenders = {
        "gymnasium": plain_gymnasium(args.steps, args.episode_len),
        "GymEnv": torchrl_rollout(gym_env, args.steps),
        "TransformedEnv(GymEnv, Compose())": torchrl_rollout(empty, args.steps),
        "GymEnv+ConfounderSampler+HistoryStack": torchrl_rollout(transformed, args.steps),
    }
    for run in contenders.values():  # warm-up: imports, spec caches, first allocations
        run()
    times: dict[str, list[float]] = {name: [] for name in contenders}
    for _ in range(args.repeats):
        for name, run in contenders.items():
            times[name].append(run())

    per_step = {name: statistics.median(t) / args.steps for name, t in times.items()}
    print(f"HalfCheetah, {args.steps} steps x {args.repeats} repeats, episodes of {args.episode_len}")
    for name, seconds in per_step.items():
        print(f"  {name:<40} {1 / seconds:>9.0f} steps/s   {seconds * 1e6:>7.1f} us/step")
    wrapper = per_step["TransformedEnv(GymEnv, Compose())"] / per_step["GymEnv"]
    print(f"wrapper_only_ratio={wrapper:.3f}  (TransformedEnv with no transform / GymEnv)")
    ratio = per_step["GymEnv+ConfounderSampler+HistoryStack"] / per_step["GymEnv"]
    print(f"overhead_ratio={ratio:.3f}")


if __name__ == "__main__":
    main()
