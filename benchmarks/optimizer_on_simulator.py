"""CEM against iCEM through the true simulator: does the optimiser itself plan well, apart from any model?

One HalfCheetah-m-d episode at mass and damping 1 (seed 0), every action planned by the optimiser
through the real MuJoCo state (``analysis.planner_ceiling.real_objective``, ``mujoco.rollout`` scoring),
with the planner's warm start (and iCEM's carried elites), horizon 30. Rows: CEM, iCEM, iCEM acting on
its final mean, iCEM with white noise, at the same population and iterations. docs/performance.md
("iCEM: return per model evaluation") compares them with the same optimisers on a learned model.

    python benchmarks/optimizer_on_simulator.py                # 60 steps, 100 x 3: ~5 min on 2 cores
    python benchmarks/optimizer_on_simulator.py --steps 200 --population 200 --iterations 5
"""

from __future__ import annotations

import argparse
import time

import torch

from torchrl_domino.analysis.planner_ceiling import make_mujoco_env, real_objective
from torchrl_domino.analysis.simulator import MujocoState, make_scorer
from torchrl_domino.planners.optimizer import cem_optimize, icem_optimize
from torchrl_domino.utils.machine import machine_header

ENV_ID = "domino_envs/HalfCheetah-m-d-v0"
ROWS = (("cem", {}), ("icem", {}), ("icem", {"keep_best": False}), ("icem", {"noise_beta": 0.0}))


def episode(kind: str, steps: int, population: int, iterations: int, **knobs) -> float:
    env = make_mujoco_env(ENV_ID, None)
    env.reset(seed=0, options={"confounders": {"mass": 1.0, "damping": 1.0}})
    simulator, scoring = MujocoState(env), make_scorer(env, "auto", 1)
    low, high = (torch.as_tensor(b).float() for b in (env.action_space.low, env.action_space.high))
    middle = ((low + high) / 2).expand(1, 30, -1)
    mean, elites, total = middle.clone(), None, 0.0
    generator = torch.Generator().manual_seed(0)
    try:
        for _ in range(steps):
            objective = real_objective(scoring, simulator.capture())
            if kind == "cem":
                mean = cem_optimize(objective, mean, 0.25, low, high, population, max(2, population // 4),
                                    iterations, generator=generator)  # fmt: skip
                act = mean
            else:
                elite_count = max(2, population // 10)
                result = icem_optimize(
                    objective, mean, 0.25, low, high, population, elite_count, iterations,
                    carried_elites=elites, generator=generator, **knobs,
                )  # fmt: skip
                mean, act, elites = result.mean, result.solution, result.elites.roll(-1, dims=2)
            total += float(env.step(act[0, 0].numpy())[1])
            mean = torch.cat([mean[:, 1:], middle[:, :1]], 1)  # the planner's warm start
    finally:
        scoring.close()
        env.close()
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--iterations", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(machine_header())
    for kind, knobs in ROWS:
        start = time.perf_counter()
        total = episode(kind, args.steps, args.population, args.iterations, **knobs)
        seconds = time.perf_counter() - start
        print(f"{kind} {knobs or ''}: return {total:.1f} over {args.steps} steps ({seconds:.0f} s)")


if __name__ == "__main__":
    main()
