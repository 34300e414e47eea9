"""CEM planning throughput: our ``ContextCEMPlanner`` against TorchRL's, and against the matmul peak.

Everything runs at the paper's settings (population 200, 50 elites, 5 CEM iterations, horizon 30) on one
randomly initialised ``ContextualDynamics(obs_dim=17, act_dim=6, context_size=20, context_mode="input",
num_heads=3)`` (HalfCheetah sizes, a 4 × 200 Swish trunk, a 2 × 10 context, normalisers fitted on random
data), scored with HalfCheetah's ``reward_fn`` (``domino_envs/HalfCheetah-m-d-v0``). The run measures:

1. actions/s of ``torchrl_domino.planners.ContextCEMPlanner`` for B = 1 and B = 8 envs planned in one call, in
   fp32 and (when the planner takes ``compute_dtype``) bf16. The context is given in the tensordict, so
   no encoder runs; ``history``/``history_mask`` are random and feed the adaptive head selection;
2. actions/s of ``torchrl.modules.CEMPlanner`` (``num_candidates=200, top_k=50, planning_horizon=30,
   optim_steps=5``) through ``DynamicsModelEnv``, a batch-unlocked ``ModelBasedEnvBase`` around the same
   model (head 0's mean, unnormalised) and reward; the context travels in the env's state. It is given
   only ``observation`` and ``context`` (the keys its env reads), so it pays for no extra keys;
3. the matmul GFLOP/s this machine reaches on the dynamics' own layer shapes: a chain of the five
   layers [rows, 43]→200, 3 × [rows, 200]→200, [rows, 200]→102 with rows = B · 200, no activations,
   run as ``F.linear`` and as ``torch.addmm(out=...)`` on a pre-transposed weight, with torch's default
   thread count. The fp32 "measured peak" is the best median over both kinds and both row counts; bf16
   is printed for information. These samples are interleaved with the planner calls, so a busy machine
   lowers the peak and the planners alike;
4. the analytical FLOP count of one planning call, 2 · rows · Σ in·out over the model's five Linears per
   horizon step, × horizon × iterations (rows = B · population); achieved GFLOP/s = FLOPs / time per
   call, the same count for every contender (so GFLOP/s ratios are speed ratios). A planner that folds
   the context into the first layer's bias and the chosen head into a [200 → 17] matmul executes fewer
   FLOPs than this count (about 14 % fewer); the run prints that count and its efficiency too, for
   information only.

5. ours alone at the B of the paper's budget (``PAPER_BATCHES``: 10, every trajectory of a collection
   iteration in one call; 24, the last evaluation's 8 train + 16 test settings), in the dtype
   ``compute_dtype=auto`` picks here, against that dtype's matmul peak at the same rows, and the
   ceiling that exact Swish activations leave: the share of a step they take beside the matmuls at
   their ``addmm(out=)`` speed (:func:`swish_share`).

Each (contender, B) has its own planner instance, so our per-env warm start works as in use (most
``history_mask`` rows are valid: the envs are mid-episode). Every contender is warmed up, then the
contenders run interleaved, round after round, and each reports the median of its per-call times
(actions/s = B / median). The last three lines are ``ratio_vs_torchrl=<ours / TorchRL actions/s at
B = 8>`` (ours = our fastest variant, named on the line above), ``flop_efficiency=<ours' achieved
GFLOP/s at B = 8 / measured fp32 peak>`` and ``peak_fraction=<ours' achieved GFLOP/s / the matmul peak at
the same rows, the lower of B = 10 and 24>``, both in the dtype ``compute_dtype=auto`` picks on this machine
(named on the line); the B = 1 ratio comes before them. On a CPU without native bf16 the bf16 planner and
peaks are skipped (the first lines say why): they would time torch's emulation.

    python benchmarks/planner.py                  # ~4 min on the 2-core CPU
    python benchmarks/planner.py --quick          # ~1.5 min, fewer rounds
    python benchmarks/planner.py --device cuda    # on a GPU
    python benchmarks/planner.py --ensemble       # the ensemble rows alone (~2 min)

``--ensemble`` times trajectory sampling instead (issue 47): one planning call at the paper's sizes for
B = 1 and 10 envs, in the dtype ``compute_dtype=auto`` picks, through (E members, P particles) = (1, 1),
(1, 5), (5, 5), (5, 20), each particle through its own member only, and (5, 5) through the generic
``predict_delta`` path that runs every member on every particle (the path before the fix). Its last
lines are ``ensemble_ratio_equal_rows=<(5, 5) / (1, 5) ms per call>`` (the members' price at the same
rows) and ``ensemble_ratio_vs_single=<(5, 5) / (1, 1)>`` (five particles are five times the rows).
"""

from __future__ import annotations

import argparse
import inspect
import os
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import torch
import torch.nn.functional as F  # noqa: N812  (the conventional alias)
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import Tensor, nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import ModelBasedEnvBase
from torchrl.modules import CEMPlanner as TorchRLCEMPlanner

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.modules import ContextualDynamics
from torchrl_domino.utils.compute_dtype import resolve_compute_dtype
from torchrl_domino.utils.machine import machine_header

ENV_ID = "domino_envs/HalfCheetah-m-d-v0"
OBS_DIM, ACT_DIM = 17, 6
NUM_CONTEXTS, CONTEXT_DIM = 2, 10  # N, m: a 20-d context
HISTORY_LEN = 10
POPULATION, NUM_ELITES, ITERATIONS, HORIZON = 200, 50, 5, 30
BATCHES = (1, 8)  # every contender
# ours only: the envs one call plans on the paper's budget, in collection (one per trajectory of an
# iteration) and in the last evaluation (8 train + 16 test settings)
PAPER_BATCHES = (10, 24)


# --------------------------------------------------------------------------- model, reward, inputs


def build_dynamics(seed: int = 0, device: torch.device | str = "cpu") -> ContextualDynamics:
    torch.manual_seed(seed)
    dynamics = ContextualDynamics(
        obs_dim=OBS_DIM,
        act_dim=ACT_DIM,
        context_size=NUM_CONTEXTS * CONTEXT_DIM,
        context_mode="input",
        num_heads=3,
    )
    # Non-trivial normalisers, as after fitting on data.
    obs = torch.randn(4096, OBS_DIM) * 2.0
    action = torch.rand(4096, ACT_DIM) * 2 - 1
    next_obs = obs + 0.1 * torch.randn(4096, OBS_DIM)
    dynamics.fit_normalizers(obs, action, next_obs)
    return dynamics.eval().requires_grad_(False).to(device)


def linear_shapes(dynamics: ContextualDynamics) -> list[tuple[int, int]]:
    """``(in, out)`` of every Linear of the model, in forward order."""
    return [(m.in_features, m.out_features) for m in dynamics.modules() if isinstance(m, nn.Linear)]


def planning_flops(shapes: list[tuple[int, int]], batch: int) -> float:
    """Matmul FLOPs of one planning call: 2 · rows · Σ in·out per horizon step, × horizon × iterations."""
    rows = batch * POPULATION
    return 2.0 * rows * sum(i * o for i, o in shapes) * HORIZON * ITERATIONS


def synchronize(device: torch.device) -> None:
    """Waits for queued GPU work, so that a timer measures it (a no-op on the CPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def cpu_times() -> list[int] | None:
    """The aggregate ``cpu`` line of ``/proc/stat`` (jiffies), or None off Linux."""
    try:
        with open("/proc/stat") as stat:
            return [int(x) for x in stat.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def steal_share(before: list[int] | None, after: list[int] | None) -> str:
    """How much CPU time the hypervisor stole (and how busy the machine was) between two readings."""
    if before is None or after is None or len(before) < 8:
        return "n/a"
    diff = [b - a for a, b in zip(before, after, strict=True)]
    total = sum(diff[:8]) or 1
    busy = total - diff[3] - diff[4]  # minus idle and iowait
    return f"steal {100 * diff[7] / total:.1f} %, busy {100 * busy / total:.1f} % of all cores"


def folded_flops(batch: int) -> float:
    """FLOPs of the same call when the context, normalisers and head choice are folded into the weights:
    first layer (o + a) → 200, three 200 → 200, one 200 → o head."""
    rows = batch * POPULATION
    per_row = (OBS_DIM + ACT_DIM) * 200 + 3 * 200 * 200 + 200 * OBS_DIM
    return 2.0 * rows * per_row * HORIZON * ITERATIONS


def make_inputs(batch: int, seed: int = 1, device: torch.device | str = "cpu") -> TensorDict:
    gen = torch.Generator().manual_seed(seed + batch)
    transition = 2 * OBS_DIM + ACT_DIM
    return TensorDict(
        {
            "observation": torch.randn(batch, OBS_DIM, generator=gen),
            "context": torch.randn(batch, NUM_CONTEXTS, CONTEXT_DIM, generator=gen),
            "history": torch.randn(batch, HISTORY_LEN, transition, generator=gen),
            "history_mask": torch.rand(batch, HISTORY_LEN, generator=gen) < 0.8,
        },
        batch_size=[batch],
    ).to(device)


# --------------------------------------------------------------------------- TorchRL's side


class _WorldModel(nn.Module):
    """``(observation, action, context) -> (next observation, reward)``: head 0's mean, in state units."""

    def __init__(self, dynamics: ContextualDynamics, reward_fn: Callable[[Tensor, Tensor, Tensor], Tensor]):
        super().__init__()
        self.dynamics = dynamics
        self.reward_fn = reward_fn

    def forward(self, observation: Tensor, action: Tensor, context: Tensor) -> tuple[Tensor, Tensor]:
        net = self.dynamics.module
        mean, _ = net(observation, action, context)  # normalised Δ, [*, E, K, o]
        next_obs = observation + net.delta_normalizer.inverse(mean[..., 0, 0, :])
        reward = self.reward_fn(observation, action, next_obs).unsqueeze(-1)
        return next_obs, reward.to(observation.dtype)


class DynamicsModelEnv(ModelBasedEnvBase):
    """A batch-unlocked ``ModelBasedEnvBase`` around ``ContextualDynamics`` and a ``reward_fn``.

    ``observation`` is the observation; ``context`` ``[N, m]`` is state: it is kept from one step to the
    next (``step_mdp`` carries state keys over) and fed to the model on every step.
    """

    def __init__(self, dynamics: ContextualDynamics, reward_fn: Callable, device: str = "cpu") -> None:
        world_model = TensorDictModule(
            _WorldModel(dynamics, reward_fn),
            in_keys=["observation", "action", "context"],
            out_keys=["observation", "reward"],
        )
        super().__init__(world_model, device=device)
        self.observation_spec = Composite(observation=Unbounded((OBS_DIM,)))
        self.state_spec = Composite(context=Unbounded((NUM_CONTEXTS, CONTEXT_DIM)))
        self.action_spec = Bounded(-1.0, 1.0, (ACT_DIM,))
        self.reward_spec = Unbounded((1,))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDict:
        batch = tensordict.batch_size if tensordict is not None else self.batch_size
        out = TensorDict(batch_size=batch, device=self.device)
        out.update(self.full_observation_spec.rand(batch))
        out.update(self.full_state_spec.rand(batch))
        return out


def build_torchrl_planner(
    dynamics: ContextualDynamics, reward_fn: Callable, device: torch.device
) -> TorchRLCEMPlanner:
    env = DynamicsModelEnv(dynamics, reward_fn, device=str(device))
    return TorchRLCEMPlanner(
        env, planning_horizon=HORIZON, optim_steps=ITERATIONS, num_candidates=POPULATION, top_k=NUM_ELITES
    )


# --------------------------------------------------------------------------- our side


def build_our_planners(
    dynamics: ContextualDynamics,
    reward_fn: Callable,
    quiet: bool = False,
    device: torch.device | str = "cpu",
    bf16: bool = True,
) -> dict[str, nn.Module]:
    """``{"fp32": planner, "bf16": planner}`` (bf16 only if asked and the planner takes
    ``compute_dtype``)."""
    try:
        from torchrl_domino.planners import ContextCEMPlanner
    except ImportError as err:
        if not quiet:
            print(f"# our planner is not available ({err}); measuring TorchRL's side and the peak only")
        return {}
    kwargs = {
        "action_low": torch.full((ACT_DIM,), -1.0),
        "action_high": torch.full((ACT_DIM,), 1.0),
        "context_encoder": None,
        "horizon": HORIZON,
        "population": POPULATION,
        "num_elites": NUM_ELITES,
        "iterations": ITERATIONS,
    }
    planners = {"fp32": ContextCEMPlanner(dynamics, reward_fn, **kwargs)}
    has_dtype = "compute_dtype" in inspect.signature(ContextCEMPlanner).parameters
    if bf16 and has_dtype:
        planners["bf16"] = ContextCEMPlanner(dynamics, reward_fn, compute_dtype=torch.bfloat16, **kwargs)
    elif bf16 and not quiet:
        print("# our planner has no compute_dtype argument: fp32 only")
    return {name: planner.to(device) for name, planner in planners.items()}


# --------------------------------------------------------------------------- timing


def call_timer(planner: nn.Module, inputs: TensorDict) -> Callable[[], float]:
    """One planning call on a fresh copy of ``inputs`` (so no warm-start state leaks between calls)."""

    def run() -> float:
        td = inputs.clone()
        synchronize(inputs.device)
        start = time.perf_counter()
        with torch.no_grad():
            out = planner(td)
        synchronize(inputs.device)
        elapsed = time.perf_counter() - start
        action = out["action"]
        if action.shape != (inputs.shape[0], ACT_DIM) or not torch.isfinite(action).all():
            raise RuntimeError(f"bad action from {type(planner).__name__}: {tuple(action.shape)}")
        return elapsed

    return run


MATMUL_KINDS = ("linear", "addmm")


def matmul_timer(
    shapes: list[tuple[int, int]], rows: int, dtype: torch.dtype, kind: str, reps: int, device: torch.device
) -> Callable[[], float]:
    """``reps`` passes of a chain of matmuls on the model's layer shapes; the timer returns GFLOP/s.

    ``kind="linear"``: ``F.linear(x, w, b)`` as the model's layers run it (a fresh output each time);
    ``kind="addmm"``: ``torch.addmm(b, x, wᵀ, out=buffer)`` on a pre-transposed contiguous weight into a
    preallocated output (no allocation): usually the faster of the two, so the better "peak".
    """
    gen = torch.Generator().manual_seed(rows)
    weights = [(torch.randn(o, i, generator=gen) * i**-0.5).to(device, dtype) for i, o in shapes]
    biases = [torch.zeros(o, dtype=dtype, device=device) for _, o in shapes]
    inputs = [torch.randn(rows, i, generator=gen).to(device, dtype) for i, _ in shapes]
    flops = 2.0 * rows * sum(i * o for i, o in shapes) * reps
    if kind == "linear":
        layers = [(F.linear, x, w, b, None) for x, w, b in zip(inputs, weights, biases, strict=True)]
    else:
        layers = [
            (torch.addmm, b, x, w.t().contiguous(), torch.empty(rows, w.shape[0], dtype=dtype, device=device))
            for x, w, b in zip(inputs, weights, biases, strict=True)
        ]

    def run() -> float:
        synchronize(device)
        start = time.perf_counter()
        for _ in range(reps):
            for fn, a, b, c, out in layers:
                if out is None:
                    fn(a, b, c)
                else:
                    fn(a, b, c, out=out)
        synchronize(device)
        return flops / (time.perf_counter() - start) / 1e9

    return run


DTYPE_NAMES = {torch.float32: "fp32", torch.bfloat16: "bf16"}


def peak_timers(
    shapes: list[tuple[int, int]],
    batches: tuple[int, ...],
    device: torch.device,
    dtypes: tuple[torch.dtype, ...] = (torch.float32, torch.bfloat16),
) -> dict[tuple[str, str, int], Callable[[], float]]:
    """``(dtype name, kind, B) -> timer`` at rows = B · population, ~0.1 s a sample."""
    timers = {}
    for batch in batches:
        reps = max(1, 200 // batch)
        for dtype in dtypes:
            name = DTYPE_NAMES[dtype]
            for kind in MATMUL_KINDS:
                timers[name, kind, batch] = matmul_timer(
                    shapes, batch * POPULATION, dtype, kind, reps, device
                )
    return timers


def swish_share(
    shapes: list[tuple[int, int]],
    batch: int,
    device: torch.device,
    reps: int = 20,
    dtype: torch.dtype = torch.bfloat16,
) -> float:
    """The share of a ``dtype`` model step that its Swish activations take when the matmuls run at their
    ``addmm(out=)`` speed: time(Swish) / (time(matmuls) + time(Swish)) at rows = B · population, one
    Swish per hidden layer, in place, as the planner's folded path runs them. ``1 − share`` bounds the
    fraction of the matmul peak a planner that computes the paper's Swish exactly can reach."""
    rows = batch * POPULATION
    gen = torch.Generator().manual_seed(batch)
    hidden = [torch.randn(rows, o, generator=gen).to(device, dtype) for _, o in shapes[:-1]]
    matmuls = matmul_timer(shapes, rows, dtype, "addmm", reps, device)
    flops = 2.0 * rows * sum(i * o for i, o in shapes) * reps

    def swish_seconds() -> float:
        total = 0.0
        for _ in range(reps):
            fresh = [h.clone() for h in hidden]  # Swish applied again and again would drift to denormals
            synchronize(device)
            start = time.perf_counter()
            for h in fresh:
                F.silu(h, inplace=True)
            synchronize(device)
            total += time.perf_counter() - start
        return total

    matmul_seconds = statistics.median(flops / (matmuls() * 1e9) for _ in range(5))
    swish = statistics.median(swish_seconds() for _ in range(5))
    return swish / (matmul_seconds + swish)


class _GenericPath(nn.Module):
    """The model behind an interface other than ``ContextualDynamics``, so that the planner takes the
    generic ``predict_delta`` path (every member and head on every row)."""

    def __init__(self, dynamics: ContextualDynamics) -> None:
        super().__init__()
        self.inner = dynamics
        self.ensemble_size, self.num_heads = dynamics.ensemble_size, dynamics.num_heads

    def predict_delta(self, *args: Tensor) -> tuple[Tensor, Tensor]:
        return self.inner.predict_delta(*args)


ENSEMBLE_CASES = (("1x1", 1, 1), ("1x5", 1, 5), ("5x5", 5, 5), ("5x5-generic", 5, 5), ("5x20", 5, 20))


def ensemble_rows(args: argparse.Namespace, device: torch.device) -> None:
    """The ``--ensemble`` rows: ms per planning call by (members × particles), interleaved."""
    reward_fn = gym.make(ENV_ID).unwrapped.reward_fn
    planners: dict[tuple[str, int], nn.Module] = {}
    from torchrl_domino.planners import ContextCEMPlanner

    for name, members, particles in ENSEMBLE_CASES:
        torch.manual_seed(args.seed)
        dynamics = ContextualDynamics(OBS_DIM, ACT_DIM, NUM_CONTEXTS * CONTEXT_DIM, "input", 3,
                                      ensemble_size=members)  # fmt: skip
        dynamics = dynamics.eval().requires_grad_(False).to(device)
        model = _GenericPath(dynamics) if name.endswith("generic") else dynamics
        for batch in (1, 10):
            planners[name, batch] = ContextCEMPlanner(
                model, reward_fn, -torch.ones(ACT_DIM), torch.ones(ACT_DIM), horizon=HORIZON,
                population=POPULATION, num_elites=NUM_ELITES, iterations=ITERATIONS,
                num_particles=particles, compute_dtype="auto",
            ).to(device)  # fmt: skip
    runners = {key: call_timer(p, make_inputs(key[1], device=device)) for key, p in planners.items()}
    for run in runners.values():
        for _ in range(args.warmup):
            run()
    times: dict[tuple[str, int], list[float]] = {key: [] for key in runners}
    for _ in range(max(3, args.rounds // 3)):
        for key, run in runners.items():
            times[key].append(run())
    median = {key: statistics.median(values) for key, values in times.items()}
    print(f"{'members x particles':<20} {'B':>3} {'ms/call':>9} {'model rows/call':>16}")
    for (name, batch), value in median.items():
        particles = dict((n, p) for n, _, p in ENSEMBLE_CASES)[name]
        rows = batch * POPULATION * particles * HORIZON * ITERATIONS
        print(f"{name:<20} {batch:>3} {value * 1e3:9.1f} {rows:16d}")
    for batch in (1, 10):
        fix = median["5x5-generic", batch] / median["5x5", batch]
        print(f"B={batch}: own-member routing is {fix:.2f}x faster than every member on every row")
        print(f"B={batch}: 5x5 / 1x5 = {median['5x5', batch] / median['1x5', batch]:.3f}; "
              f"5x5 / 1x1 = {median['5x5', batch] / median['1x1', batch]:.3f}")  # fmt: skip
    worst_equal = max(median["5x5", b] / median["1x5", b] for b in (1, 10))
    worst_single = max(median["5x5", b] / median["1x1", b] for b in (1, 10))
    print(f"ensemble_ratio_equal_rows={worst_equal:.3f}  (the higher of B = 1, 10)")
    print(f"ensemble_ratio_vs_single={worst_single:.3f}  (the higher of B = 1, 10)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15, help="interleaved rounds of planning calls")
    parser.add_argument("--b1-calls", type=int, default=3, help="calls per round at B = 1 (they are short)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed calls per contender first")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="3 rounds, 1 warm-up call: < 60 s")
    parser.add_argument("--device", default="cpu", help="where the models and planners run (cpu, cuda)")
    parser.add_argument("--ensemble", action="store_true", help="the ensemble and particle rows instead")
    args = parser.parse_args()
    device = torch.device(args.device)
    if args.quick:
        args.rounds, args.b1_calls, args.warmup = 3, 2, 1
    torch.manual_seed(args.seed)
    wall_start, cpu_start = time.perf_counter(), cpu_times()
    print(machine_header())
    auto = resolve_compute_dtype("auto", device)  # the dtype the recipes' planner runs in here
    bf16 = auto.dtype == torch.bfloat16
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load avg {load}; planner compute_dtype {auto.reason}")
    if args.ensemble:
        ensemble_rows(args, device)
        print(f"machine during the run: {steal_share(cpu_start, cpu_times())}")
        return
    if not bf16:
        print(f"# bf16 planner and peaks skipped: {auto.reason} (emulated bf16 would measure the emulation)")
    print(
        f"settings: population={POPULATION} elites={NUM_ELITES} iterations={ITERATIONS} horizon={HORIZON}; "
        f"obs={OBS_DIM} act={ACT_DIM} context={NUM_CONTEXTS}x{CONTEXT_DIM}; rounds={args.rounds}"
    )

    dynamics = build_dynamics(args.seed, device)
    reward_fn = gym.make(ENV_ID).unwrapped.reward_fn
    shapes = linear_shapes(dynamics)
    print("layers (in, out): " + ", ".join(f"{i}->{o}" for i, o in shapes))

    # One planner per (contender, B), so that our per-env warm start behaves as in use.
    planners: dict[tuple[str, int], nn.Module] = {}
    for batch in (*BATCHES, *PAPER_BATCHES):
        if batch in BATCHES:
            planners["torchrl", batch] = build_torchrl_planner(dynamics, reward_fn, device)
        for name, planner in build_our_planners(dynamics, reward_fn, batch > 1, device, bf16).items():
            planners[f"ours-{name}", batch] = planner
    names = list(dict.fromkeys(name for name, _ in planners))
    runners: dict[tuple[str, int], Callable[[], float]] = {}
    for key, planner in planners.items():  # contenders of one B side by side: the same machine
        inputs = make_inputs(key[1], device=device)
        given = inputs.select("observation", "context") if key[0] == "torchrl" else inputs
        runners[key] = call_timer(planner, given)
    dtypes = (torch.float32, torch.bfloat16) if bf16 else (torch.float32,)
    peaks = peak_timers(shapes, (*BATCHES, *PAPER_BATCHES), device, dtypes)

    for run in [*runners.values(), *peaks.values()]:
        for _ in range(args.warmup):
            run()
    times: dict[tuple[str, int], list[float]] = {key: [] for key in runners}
    gflops: dict[tuple[str, str, int], list[float]] = {key: [] for key in peaks}
    for _ in range(args.rounds):  # planners and matmul peaks interleaved: the same noise hits all
        for key, run in runners.items():
            for _ in range(args.b1_calls if key[1] == 1 else 1):
                times[key].append(run())
        for key, run in peaks.items():
            gflops[key].append(run())

    # 3. the matmul peak on the same shapes: the best median over kinds and row counts.
    peak = {key: statistics.median(values) for key, values in gflops.items()}
    for (name, kind, batch), value in peak.items():
        print(f"matmul {name} {kind:<6} rows={batch * POPULATION:5d} (B={batch}): {value:7.1f} GFLOP/s")
    fp32_peak = max(value for (name, _, _), value in peak.items() if name == "fp32")
    bf16_peaks = [value for (name, _, _), value in peak.items() if name == "bf16"]
    bf16_info = f" (bf16, for information: {max(bf16_peaks):.1f})" if bf16_peaks else ""
    print(f"measured fp32 peak = {fp32_peak:.1f} GFLOP/s{bf16_info}")

    # 1, 2 and 4: the planners.
    header = ("contender", "B", "ms/call", "actions/s", "GFLOP/call", "GFLOP/s", "eff")
    print("{:<12} {:>2} {:>9} {:>10} {:>11} {:>8} {:>6}".format(*header))
    rate: dict[tuple[str, int], float] = {}
    achieved: dict[tuple[str, int], float] = {}
    for (name, batch), values in sorted(times.items(), key=lambda item: item[0][1]):
        median = statistics.median(values)
        flops = planning_flops(shapes, batch)
        rate[name, batch] = batch / median
        achieved[name, batch] = flops / median / 1e9
        print(
            f"{name:<12} {batch:>2} {median * 1e3:9.1f} {rate[name, batch]:10.2f} {flops / 1e9:11.2f} "
            f"{achieved[name, batch]:8.1f} {achieved[name, batch] / fp32_peak:6.3f}"
        )
    print(f"(eff = GFLOP/s / measured fp32 peak; total wall time {time.perf_counter() - wall_start:.1f} s)")
    print(f"machine during the run: {steal_share(cpu_start, cpu_times())} (noisy when steal is high)")

    ours = [name for name in names if name.startswith("ours")]
    if not ours:
        print("our planner (torchrl_domino/planners/cem.py) does not exist yet: no ratio to report")
        print("ratio_vs_torchrl=nan")
        print("flop_efficiency=nan")
        return
    for name in ours:
        for batch in BATCHES:
            print(f"ratio {name} / torchrl at B={batch}: {rate[name, batch] / rate['torchrl', batch]:.2f}")
    best = max(ours, key=lambda name: rate[name, 8])
    folded = folded_flops(8) / (8 / rate[best, 8]) / 1e9
    print(
        f"info only: with context, normalisers and head folded into the weights a call is "
        f"{folded_flops(8) / 1e9:.2f} GFLOP at B=8; on that count {best} runs {folded:.1f} GFLOP/s "
        f"({folded / fp32_peak:.3f} of the fp32 peak)"
    )
    best1 = max(ours, key=lambda name: rate[name, 1])
    print(f"ratio_vs_torchrl_b1={rate[best1, 1] / rate['torchrl', 1]:.3f}  ({best1}, our fastest at B=1)")
    print(f"ours = {best} (our fastest variant at B=8); flop_efficiency is against the fp32 peak")
    print(f"ratio_vs_torchrl={rate[best, 8] / rate['torchrl', 8]:.3f}")
    print(f"flop_efficiency={achieved[best, 8] / fp32_peak:.3f}")
    # Against the matmul peak of the dtype compute_dtype=auto picks, at the paper's B and the same rows.
    dtype_name = DTYPE_NAMES[auto.dtype]
    contender = f"ours-{dtype_name}"
    if contender not in names:
        print(f"peak_fraction=nan  ({auto.name}: no such planner here)")
        return
    fractions = {}
    for batch in PAPER_BATCHES:
        peak_at = max(value for (name, _, b), value in peak.items() if name == dtype_name and b == batch)
        fractions[batch] = achieved[contender, batch] / peak_at
        ceiling = 1 - swish_share(shapes, batch, device, dtype=auto.dtype)
        print(
            f"{contender} at B={batch}: {achieved[contender, batch]:.1f} GFLOP/s of a {peak_at:.1f} "
            f"{dtype_name} peak = {fractions[batch]:.3f}; exact Swish caps it at {ceiling:.3f} here"
        )
    print(
        f"peak_fraction={min(fractions.values()):.3f}  ({auto.name}, the dtype compute_dtype=auto picks "
        f"here; the lower of B = {PAPER_BATCHES})"
    )


if __name__ == "__main__":
    main()
