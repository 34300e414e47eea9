r"""Env steps per second of a PPO run's collection and evaluation: ours, the pipeline before it, and the
physics floor, side by side in one run.

The three contenders run the same policy network (the PPO+DOMINO actor, and the frozen set encoder
that writes its context) on the same env:

* **vector (ours)**: what ``PPOTrainer`` runs. Collection: a TorchRL ``Collector`` over the
  ``env.num_envs`` copies of one vector env (gymnasium ``SyncVectorEnv`` in this process, TorchRL's
  ``GymWrapper``, ``ConfounderSampler`` → ``DoubleToFloat`` → ``HistoryStack`` → ``ContextTransform`` →
  ``RewardSum``), ``rollout_len`` steps per copy. Evaluation: ``PPOTrainer.evaluate_policy``, one
  episode of the deterministic policy in every evaluated setting, each a copy of one vector env.
* **batched envs (before)**: the pipeline up to commit 495c711. Collection: a ``ParallelEnv`` of
  ``num_envs`` single envs (a process each) with ``ContextTransform`` and ``RewardSum`` on top.
  Evaluation: a ``SerialEnv`` of one single env per setting.
* **vector, TorchRL's TanhNormal actor** (collection only): ours with TorchRL's ``ProbabilisticActor``
  over the same network, which builds a ``TanhNormal`` at every call, where ours
  (``TanhNormalActor``) writes the same draw and log-probability out; ``actor_ratio_vs_torchrl=``
  is its collection time / ours.
* **gymnasium (floor)**: a hand-written loop over the same gymnasium envs: the confounders set per
  episode, the history kept in numpy, the encoder's and the actor's ``nn.Module`` called on plain
  tensors (one call per step for all copies), the TanhNormal sample and its log-probability written
  out. No TorchRL, no tensordict.

Each round also times one PPO update (GAE, 8 epochs × 4 minibatches) on one collected batch, per frame:
the same code in both pipelines, shown so that ``--num-envs`` (frames per update) can be weighed. Beside
it, on the same batch, **plain**: the same update hand-written in PyTorch on tensors from a copy of the
weights (``PlainPPOUpdate``: the same KL-penalty objective as TorchRL computes it, minibatch order, Adam
and clipping), first checked equal to ours on that batch (the largest differences are printed). The
last line, ``update_ratio_vs_plain=``, is plain's seconds for an update / ours (1.0: TorchRL's loss and
tensordicts cost nothing), in CPU seconds of this process: the wall clock of a one-thread update on a
machine shared with other runs measures the scheduler too (both are printed; the table's update rows
are CPU time). ``--update-only`` times the updates alone, and beside them the loss's
``forward_path``\ s (``IterationKLPENPPOLoss``), with ``--compile`` also its written forward through
``torch.compile``.

Rounds interleave the contenders (one rollout of ``rollout_len`` steps per copy, then one evaluation,
each), so machine noise hits them alike; each reports its median. A run's mix is the paper's: every
``eval_every`` = 10,000 collected frames, one evaluation of ``len(settings) × episode_len`` steps. The
last lines: ``ratio_vs_before=`` (the before pipeline's seconds for that mix / ours) and
``ratio_vs_gymnasium=`` (the floor's seconds for that mix / ours: 1.0 would mean TorchRL and our
transforms cost nothing).

    python benchmarks/ppo_throughput.py                          # Pendulum, ~2 min on 2 cores
    python benchmarks/ppo_throughput.py --env halfcheetah_m_d    # 1000-step episodes, ~6 min
    python benchmarks/ppo_throughput.py --quick
    python benchmarks/ppo_throughput.py --quick --num-envs 16     # more copies: fewer updates per frame
    python benchmarks/ppo_throughput.py --update-only             # ours against plain PyTorch, ~2 min
    python benchmarks/ppo_throughput.py --update-only --compile   # and torch.compile, ~6 min
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from functools import partial
from pathlib import Path

import torch

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.benchmarking.ppo_throughput import (
    EVAL_EVERY,
    GymnasiumLoop,
    before_collection_env,
    before_evaluation_env,
    build_ppo_trainer,
    collect_batch,
    collector_round,
    compare_with_plain,
    evaluation_round,
    plain_update_round,
    torchrl_actor,
    update_round,
)
from torchrl_domino.objectives.kl_penalty_ppo import FORWARD_PATHS
from torchrl_domino.utils.machine import machine_header


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="pendulum_m_l", help="a recipe env name (recipes/env/)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: as two runs side by side)")
    parser.add_argument(
        "--num-envs", type=int, default=2, help="copies collecting at once (env.num_envs; the recipes' 2)"
    )
    parser.add_argument("--quick", action="store_true", help="2 rounds")
    parser.add_argument("--update-only", action="store_true", help="only ours against plain (9 rounds)")
    parser.add_argument(
        "--compile",
        action="store_true",
        help="with --update-only: also torch.compile's loss (minutes to warm up)",
    )
    args = parser.parse_args()
    if args.quick:
        args.rounds = 2
    elif args.update_only and args.rounds == parser.get_default("rounds"):
        args.rounds = 9
    torch.set_num_threads(args.threads)
    print(machine_header())
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = build_ppo_trainer(args.env, Path(run_dir), args.num_envs)
        factory = trainer.env_factory
        rollout_len = trainer.frames_per_batch // factory.num_envs
        settings = [*trainer.evaluated_settings["train"], *trainer.evaluated_settings["test"]]
        eval_steps = len(settings) * factory.episode_len
        print(
            f"{factory.env_id}: {factory.num_envs} envs x {rollout_len} steps a rollout; evaluation "
            f"{len(settings)} settings x {factory.episode_len} steps; torch threads {torch.get_num_threads()}"
        )
        batch = collect_batch(trainer)
        differences = compare_with_plain(trainer, batch)
        print("plain against ours on one batch, largest |difference|: " + ", ".join(
            f"{key} {value:.1e}" for key, value in differences.items()))  # fmt: skip
        contenders = {
            ("update", "ours"): update_round(trainer, batch),
            ("update", "plain"): plain_update_round(trainer, batch),
        }
        if args.update_only:  # the loss's forward paths (IterationKLPENPPOLoss), each on the same batch
            for path in FORWARD_PATHS:
                contenders["update", f"ours, forward_path={path}"] = update_round(trainer, batch, path)
            if args.compile:
                contenders["update", "ours, written forward compiled"] = update_round(
                    trainer, batch, "written", compiled=True
                )
        if not args.update_only:
            vector_eval = trainer.evaluation_env()
            serial_eval = before_evaluation_env(trainer)
            parallel = before_collection_env(trainer)
            floor_collect = GymnasiumLoop(trainer, None, seed=0)
            floor_eval = GymnasiumLoop(trainer, settings, seed=1)
            contenders |= {
                ("collection", "vector (ours)"): collector_round(
                    trainer.collection_env(), trainer.actor, trainer.frames_per_batch
                ),
                ("collection", "vector, TorchRL's TanhNormal actor"): collector_round(
                    trainer.collection_env(), torchrl_actor(trainer.actor), trainer.frames_per_batch
                ),
                ("collection", "batched envs (before)"): collector_round(
                    parallel, trainer.actor, trainer.frames_per_batch
                ),
                ("collection", "gymnasium (floor)"): partial(floor_collect.run, rollout_len),
                ("evaluation", "vector (ours)"): evaluation_round(trainer, vector_eval),
                ("evaluation", "batched envs (before)"): evaluation_round(trainer, serial_eval),
                ("evaluation", "gymnasium (floor)"): partial(floor_eval.run, factory.episode_len, True),
            }
        for key, run in contenders.items():
            if key[0] == "update":
                seconds = run()  # warm-up
                if "compiled" in key[1]:
                    print(f"update {key[1]}: its first update (compiling) took {seconds:.1f} s")
        times: dict[tuple[str, str], list[float]] = {key: [] for key in contenders}
        for _ in range(args.rounds):
            for key, run in contenders.items():
                times[key].append(run())
        if not args.update_only:
            parallel.close()
            serial_eval.close()
        trainer.close()

    frames = trainer.frames_per_batch
    steps = {"collection": frames, "evaluation": eval_steps, "update": frames}
    per_step = {key: statistics.median(t) / steps[key[0]] for key, t in times.items()}
    print("\n| part | contender | env steps/s | µs/step |\n|---|---|---|---|")  # update: per frame
    for (part, name), seconds in per_step.items():
        print(f"| {part} | {name} | {1 / seconds:.0f} | {seconds * 1e6:.0f} |")
    for key, seconds in times.items():
        if key[0] == "update":
            wall = statistics.median(contenders[key].wall[-args.rounds :])
            print(
                f"update {key[1]}: median {statistics.median(seconds) * 1e3:.1f} ms CPU an update "
                f"({wall * 1e3:.1f} ms wall)"
            )
    update_ratio = statistics.median(times["update", "plain"]) / statistics.median(times["update", "ours"])
    if args.update_only:
        print(f"update_ratio_vs_plain={update_ratio:.3f}")
        return

    def mix_seconds(name: str) -> float:
        """Seconds per EVAL_EVERY collected frames and one evaluation."""
        return EVAL_EVERY * per_step["collection", name] + eval_steps * per_step["evaluation", name]

    ours = mix_seconds("vector (ours)")
    print(
        f"\nper {EVAL_EVERY} frames and one evaluation: ours {ours:.1f} s, before "
        f"{mix_seconds('batched envs (before)'):.1f} s, floor {mix_seconds('gymnasium (floor)'):.1f} s"
    )
    actor_ratio = (
        per_step["collection", "vector, TorchRL's TanhNormal actor"] / per_step["collection", "vector (ours)"]
    )
    print(f"actor_ratio_vs_torchrl={actor_ratio:.2f}")
    print(f"ratio_vs_before={mix_seconds('batched envs (before)') / ours:.2f}")
    print(f"ratio_vs_gymnasium={mix_seconds('gymnasium (floor)') / ours:.2f}")
    print(f"update_ratio_vs_plain={update_ratio:.3f}")


if __name__ == "__main__":
    main()
