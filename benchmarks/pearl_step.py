"""One PEARL gradient step: our ``PEARLTrainer.update`` against the same step in plain PyTorch, and the
hours of gradient steps a paper-budget run takes at the measured speed.

Both contenders take PEARL's step at the recipe's paper sizes (``recipe=pearl budget=paper``: a meta-batch
of 10 settings, each with 100 context transitions and 256 RL transitions; z of d = 5; q(z | c) a 3 × 200
MLP; actor and twin Q 3 × 300), in the trainer's order: draw the settings, their context sets (recent
steps) and their RL batches from the replay; q(z | c), one reparameterised z per setting; the SAC v2
losses (twin Q against the target Qs at a' ~ π(· | s', z), the actor on a detached z), β · KL; one Adam
step over all networks; the soft update of the target Qs.

* **ours**: the real trainer, built through the config (``compose_config`` + ``build_trainer``, the
  overrides ``algo.initial_steps=1 algo.train_steps_per_iteration=1``), its replay filled by its own
  ``collection.initial`` with one episode in each of ``--settings`` training settings. Timed: one call of
  ``_update`` (sampling, ``PEARLLoss`` through TorchRL's ``SACLoss``, the non-finite check, the logged
  means), which is the whole gradient step of a run.
* **plain**: :class:`PlainPEARLStep`, a hand-written function on raw tensors (the stored steps as plain
  tensors, ``F.linear`` on a copy of the same parameters, one ``torch.optim.Adam``, ``lerp_`` for the
  target update): the same sampling, math and update, nothing else.

A round's batch is fixed before the timers start: both contenders get the same generator state (which
settings and stored steps they draw, as ``_update`` draws them) and the same seed of torch's global RNG
(z and the actor's noise); the draw itself is timed, as part of the trainer's step. Before timing, one
step of each from the same weights and draws is compared. Losses and gradients must agree to 1e-5 of
their largest |value| (not bit-equal: ours runs the twin Qs under ``vmap``, and TorchRL's tanh clamps at
1 − 1e-6, which matters only at saturation). The weights are compared by their change, element by
element: Adam's first step is about ±lr whatever a gradient's size, so float noise in a gradient near
Adam's ε (1e-8) can show; at most 1e-4 of the weights (of the target weights) may have changed by more
than lr / 100 (τ · lr / 100) apart. Each round times one step of each contender, interleaved (the order
alternates); each reports its median.

Then, per env of ``--envs``, the paper budget's gradient steps from the trainer's own numbers (the initial
pool ``initial_pool_steps``, then iterations of the trainer's ``frames_per_iteration``
frames while frames < total_frames, ``train_steps_per_iteration`` each) and their hours at ours' median
(single thread by default, as runs are launched side by side). The step is timed on each env: it is
cheap, and its cost barely depends on the env (only the first layers' inputs change, 7–11 features).
The last line is ``ratio_vs_plain=<plain ms / ours ms>`` of the first env.

    python benchmarks/pearl_step.py            # 15 rounds per env, ~40 s beside two training runs
    python benchmarks/pearl_step.py --quick    # 4 rounds, ~22 s
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from torchrl_domino.benchmarking.pearl_step import build, measure, paper_budget
from torchrl_domino.utils.machine import machine_header


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", default=["pendulum_m_l", "cartpole_swingup_f_l"],
                        help="env config names (recipes/env/); the ratio is the first's")  # fmt: skip
    parser.add_argument("--rounds", type=int, default=15, help="interleaved timed steps per contender")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--settings", type=int, default=10, help="training settings in the replay")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (runs go side by side)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="4 rounds, 1 warm-up step")
    args = parser.parse_args()
    if args.quick:
        args.rounds, args.warmup = 4, 1
    torch.set_num_threads(args.threads)
    print(machine_header())
    print(f"PEARL paper-size gradient step; {args.rounds} rounds; torch threads {torch.get_num_threads()}")
    rows = {}
    for env in args.envs:
        with tempfile.TemporaryDirectory() as run_dir:
            start = time.perf_counter()
            trainer = build(env, args.settings, args.seed, Path(run_dir))
            built = time.perf_counter() - start
            print(f"{env}: meta-batch {trainer.meta_batch} x {trainer.batch_size} RL + "
                  f"{trainer.collection.embedding_batch_size} context; {len(trainer.replay)} steps of "
                  f"{args.settings} settings stored, {built:.1f} s to build")  # fmt: skip
            rows[env] = measure(trainer, args.rounds, args.warmup, args.seed), paper_budget(env, trainer)
            trainer.close()
    print(f"{'env':<22} {'ours ms':>8} {'plain ms':>9} {'ratio':>6}")
    for env, (ms, _) in rows.items():
        print(f"{env:<22} {ms['ours']:8.1f} {ms['plain']:9.1f} {ms['plain'] / ms['ours']:6.3f}")
    print("paper budget (gradient steps only, at ours' median on this env, the threads above):")
    for env, (ms, b) in rows.items():
        hours = b["steps"] * ms["ours"] / 3.6e6
        print(f"  {env}: {b['total_frames']} frames = pool {b['pool']} ({b['settings']} training settings) + "
              f"{b['iterations']} iterations x {b['per_iteration']}; {b['steps']} gradient steps "
              f"x {ms['ours'] / 1e3:.3f} s = {hours:.1f} h")  # fmt: skip
    ms = rows[args.envs[0]][0]
    print(f"ratio_vs_plain={ms['plain'] / ms['ours']:.3f}")


if __name__ == "__main__":
    main()
