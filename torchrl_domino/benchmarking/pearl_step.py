"""One PEARL gradient step in plain PyTorch (:class:`PlainPEARLStep`), to check and time ``PEARLTrainer``'s
update against, and the gradient steps of a paper-budget run (:func:`paper_budget`).
``benchmarks/pearl_step.py`` is its command line.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
import torch.nn.functional as F  # noqa: N812  (the conventional alias)
from tensordict import TensorDict, TensorDictBase
from torch import Tensor

from torchrl_domino import keys
from torchrl_domino.modules.pearl_context import MIN_VARIANCE
from torchrl_domino.train import build_trainer
from torchrl_domino.training import PEARLTrainer
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.pearl.collection import episodes_for, initial_pool_steps

Layers = list[tuple[Tensor, Tensor]]


PAPER = ["recipe=pearl", "budget=paper", "logger=none", "progress=false"]


LOSSES = ("loss_qvalue", "loss_actor", "loss_alpha", "loss_kl")


TOLERANCE = {"losses": 1e-5, "gradients": 1e-5, "weights off": 1e-4, "targets off": 1e-4}


# ---------------------------------------------------------------------------------------------- ours
def build(env: str, settings: int, seed: int, run_dir: Path, overrides: Sequence[str] = ()) -> PEARLTrainer:
    """The paper-budget trainer of ``env`` with one gradient step per ``_update`` and its replay holding
    one episode in each of the first ``settings`` training settings (z from the prior)."""
    steps = ["algo.initial_steps=1", "algo.train_steps_per_iteration=1", f"seed={seed}", *overrides]
    trainer = build_trainer(compose_config([*PAPER, f"env={env}", *steps]), run_dir)
    # the step's cost does not depend on how many settings the replay holds; all of them take 20-30 s
    trainer.collection.train_settings = trainer.collection.train_settings[:settings]
    trainer.collection.initial(trainer.initial_episodes, False)
    return trainer


def _mlp_layers(params: TensorDictBase) -> Layers:
    """The ``(weight, bias)`` of each linear layer of a TorchRL ``MLP``'s parameters, in order."""
    flat = params.flatten_keys(".")
    # .keys(): iterating a TensorDict walks its batch dims, not its keys
    names = [key.removesuffix(".weight") for key in flat.keys() if key.endswith(".weight")]  # noqa: SIM118
    names.sort(key=lambda name: int(name.rsplit(".", 1)[1]))
    return [(flat[f"{name}.weight"], flat[f"{name}.bias"]) for name in names]


def our_tensors(trainer: PEARLTrainer, grads: bool = False) -> dict[str, list[Tensor]]:
    """The trainer's networks (or their gradients) as lists of tensors: encoder, actor, Q1, Q2, target
    Q1, target Q2."""
    sac = trainer.loss_module.sac

    def of(t: Tensor) -> Tensor:
        return t.grad if grads else t

    out = {
        "encoder": _mlp_layers(TensorDict.from_module(trainer.loss_module.inference.module)),
        "actor": _mlp_layers(sac.actor_network_params),
    }
    out = {name: [(of(w), of(b)) for w, b in layers] for name, layers in out.items()}
    for k in range(sac.num_qvalue_nets):  # the twin Qs are stacked along a first dim of 2
        out[f"q{k}"] = [(of(w)[k], of(b)[k]) for w, b in _mlp_layers(sac.qvalue_network_params)]
        if not grads:
            out[f"target_q{k}"] = [(w[k], b[k]) for w, b in _mlp_layers(sac.target_qvalue_network_params)]
    return {name: [t for layer in layers for t in layer] for name, layers in out.items()}


# ---------------------------------------------------------------------------------------------- plain
def _mlp(x: Tensor, layers: Layers) -> Tensor:
    for i, (weight, bias) in enumerate(layers):
        x = F.linear(x, weight, bias)
        if i < len(layers) - 1:
            x = F.relu(x)
    return x


def _pairs(tensors: list[Tensor]) -> Layers:
    return list(zip(tensors[::2], tensors[1::2], strict=True))


class PlainPEARLStep:
    """PEARL's gradient step on raw tensors, over copies of ``trainer``'s weights and stored steps."""

    def __init__(self, trainer: PEARLTrainer) -> None:
        loss, sac, replay = trainer.loss_module, trainer.loss_module.sac, trainer.replay
        self.tensors = {
            name: [t.detach().clone().requires_grad_(not name.startswith("target")) for t in tensors]
            for name, tensors in our_tensors(trainer).items()
        }
        self.encoder, self.actor = _pairs(self.tensors["encoder"]), _pairs(self.tensors["actor"])
        self.q = [_pairs(self.tensors[f"q{k}"]) for k in range(2)]
        self.target_q = [_pairs(self.tensors[f"target_q{k}"]) for k in range(2)]
        trained = [t for name, ts in self.tensors.items() if not name.startswith("target") for t in ts]
        self.optimizer = torch.optim.Adam(trained, lr=trainer.optimizer.defaults["lr"])
        self.meta_batch, self.batch_size = trainer.meta_batch, trainer.batch_size
        self.context_size = trainer.collection.embedding_batch_size
        self.kl_weight, self.reward_scale = loss.kl_weight, loss.reward_scale
        self.gamma, self.tau = float(sac.value_estimator.gamma), 1.0 - trainer.target_update.eps
        self.alpha, self.log_alpha = float(sac.log_alpha.exp()), float(sac.log_alpha)
        self.target_entropy = float(sac.target_entropy)
        space = trainer.actor.spec[keys.ACTION].space
        self.action_mid, self.action_half = (space.high + space.low) / 2, (space.high - space.low) / 2
        # NormalParamExtractor's default: softplus(x + inv_softplus(1 − 0.01)) + 0.01, then ≥ 1e-4
        self.scale_bias = math.log(math.expm1(1.0 - 0.01))
        steps = replay.buffer.storage[torch.arange(len(replay))]
        self.obs, self.action = steps[keys.OBSERVATION], steps[keys.ACTION]
        self.next_obs = steps["next", keys.OBSERVATION]
        self.reward, self.terminated = steps["next", "reward"], steps["next", "terminated"]
        self.settings = torch.tensor(replay.settings())
        self.rl, self.recent = dict(replay.rl), dict(replay.recent)

    def _draw(self, pools: dict[int, Tensor], chosen: list[int], count: int, gen: torch.Generator) -> Tensor:
        return torch.cat([pools[s][torch.randint(len(pools[s]), (count,), generator=gen)] for s in chosen])

    def _policy(self, obs: Tensor, z: Tensor) -> tuple[Tensor, Tensor]:
        """a ~ tanh-normal π(· | s, z) rescaled to the action bounds, and its log-probability."""
        loc, raw = _mlp(torch.cat([obs, z], dim=-1), self.actor).chunk(2, dim=-1)
        scale = (F.softplus(raw + self.scale_bias) + 0.01).clamp_min(1e-4)
        x = loc + torch.randn_like(loc) * scale
        action = self.action_mid + self.action_half * torch.tanh(x)
        # torch.distributions' Normal.log_prob, written out as it is (x − loc, not the noise)
        normal = -((x - loc) ** 2) / (2 * scale**2) - scale.log() - math.log(math.sqrt(2 * math.pi))
        log_det = 2.0 * (math.log(2.0) - x - F.softplus(-2.0 * x)) + self.action_half.log()
        return action, normal.sum(-1) - log_det.sum(-1)

    def losses(self, gen: torch.Generator) -> dict[str, Tensor]:
        """The step's losses on the batch ``gen`` draws (as ``_update`` draws it)."""
        t, k, b = self.meta_batch, self.context_size, self.batch_size
        chosen = self.settings[torch.randint(len(self.settings), (t,), generator=gen)].tolist()
        c = self._draw(self.recent, chosen, k, gen)
        r = self._draw(self.rl, chosen, b, gen)
        context = torch.cat([self.obs[c], self.action[c], self.next_obs[c] - self.obs[c]], dim=-1)
        mu, raw_var = _mlp(context.view(t, k, -1), self.encoder).chunk(2, dim=-1)
        precision = F.softplus(raw_var).clamp_min(MIN_VARIANCE).reciprocal()  # product of Gaussians
        var = precision.sum(-2).clamp_min(MIN_VARIANCE).reciprocal()
        loc = (mu * precision).sum(-2) * var
        z = loc + torch.randn_like(loc) * var.sqrt()  # [T, d]
        kl = 0.5 * (var + loc**2 - 1.0 - var.log()).sum(-1)
        z_rl = z.repeat_interleave(b, dim=0)  # [T·B, d], setting-major as the RL batch
        obs, action, next_obs = self.obs[r], self.action[r], self.next_obs[r]
        with torch.no_grad():
            next_action, next_log_prob = self._policy(next_obs, z_rl)
            next_input = torch.cat([next_obs, next_action, z_rl], dim=-1)
            next_value = torch.minimum(
                *[_mlp(next_input, q).squeeze(-1) - self.alpha * next_log_prob for q in self.target_q]
            )
            target = self.reward_scale * self.reward[r].squeeze(-1)
            target = target + self.gamma * (~self.terminated[r].squeeze(-1)) * next_value
        q_input = torch.cat([obs, action, z_rl], dim=-1)
        loss_q = sum(((_mlp(q_input, q).squeeze(-1) - target) ** 2) for q in self.q).mean()
        z_fixed = z_rl.detach()  # the actor reads z without its gradient
        new_action, log_prob = self._policy(obs, z_fixed)
        actor_input = torch.cat([obs, new_action, z_fixed], dim=-1)
        detached = [[(w.detach(), bias.detach()) for w, bias in q] for q in self.q]
        min_q = torch.minimum(*[_mlp(actor_input, q).squeeze(-1) for q in detached])
        return {
            "loss_qvalue": loss_q,
            "loss_actor": (self.alpha * log_prob - min_q).mean(),
            "loss_alpha": (-self.log_alpha * (log_prob.detach() + self.target_entropy)).mean(),
            "loss_kl": self.kl_weight * kl.sum(),
        }

    def step(self, gen: torch.Generator) -> dict[str, Tensor]:
        out = self.losses(gen)
        self.optimizer.zero_grad()
        sum(out.values()).backward()
        self.optimizer.step()
        with torch.no_grad():
            for k in range(2):
                for target, source in zip(self.tensors[f"target_q{k}"], self.tensors[f"q{k}"], strict=True):
                    target.lerp_(source, self.tau)
        return {key: value.detach() for key, value in out.items()}


# ---------------------------------------------------------------------------------------------- run
def _same_draws(trainer: PEARLTrainer, plain_gen: torch.Generator, seed: int) -> None:
    """Both contenders' next step draws the same settings, steps and noise."""
    state = torch.Generator().manual_seed(seed).get_state()
    trainer.generator.set_state(state)
    plain_gen.set_state(state)
    torch.manual_seed(seed)


def check_agreement(trainer: PEARLTrainer, plain: PlainPEARLStep, seed: int) -> dict[str, float]:
    """One step of each from the same weights and draws: the largest gap of the losses and of the
    gradients (relative to the largest |value| of each), and the fractions of the trained weights and of
    the target weights whose change differs by more than 1% of its usual size (lr, τ · lr)."""
    before = {name: [t.detach().clone() for t in ts] for name, ts in plain.tensors.items()}
    gen = torch.Generator()
    _same_draws(trainer, gen, seed)
    ours_losses = trainer.update()
    torch.manual_seed(seed)
    theirs_losses = plain.step(gen)
    ours, theirs, ours_grads = our_tensors(trainer), plain.tensors, our_tensors(trainer, grads=True)
    trained = [name for name in ours if not name.startswith("target")]

    def gap(a: Sequence[Tensor], b: Sequence[Tensor]) -> float:
        scale = max(float(x.abs().max()) for x in a) or 1.0
        return max(float((x - y).abs().max()) for x, y in zip(a, b, strict=True)) / scale

    def off(names: Sequence[str], size: float) -> float:
        triples = [zip(ours[n], theirs[n], before[n], strict=True) for n in names]
        moved = [((x.detach() - y.detach()).abs() > size / 100, x0) for t in triples for x, y, x0 in t]
        return sum(int(m.sum()) for m, _ in moved) / sum(x0.numel() for _, x0 in moved)

    lr = trainer.optimizer.defaults["lr"]
    return {
        "losses": gap(
            [torch.tensor(ours_losses[f"train/{k}"]) for k in LOSSES], [theirs_losses[k] for k in LOSSES]
        ),
        "gradients": gap(
            [g for n in trained for g in ours_grads[n]], [t.grad for n in trained for t in theirs[n]]
        ),
        "weights off": off(trained, lr),
        "targets off": off([n for n in ours if n not in trained], plain.tau * lr),
    }


def timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def measure(trainer: PEARLTrainer, rounds: int, warmup: int, seed: int) -> dict[str, float]:
    """Median ms per step of each contender over ``rounds`` interleaved rounds."""
    plain, gen = PlainPEARLStep(trainer), torch.Generator()
    gaps = check_agreement(trainer, plain, seed)
    print("  ours vs plain, one step from the same weights and draws: "
          + ", ".join(f"{name} {value:.1e}" for name, value in gaps.items()))  # fmt: skip
    if any(value > TOLERANCE[name] for name, value in gaps.items()):
        raise SystemExit(f"the plain step does not compute ours ({gaps}): fix the benchmark")
    contenders = {"ours": trainer.update, "plain": lambda: plain.step(gen)}
    times: dict[str, list[float]] = {name: [] for name in contenders}
    for i in range(warmup + rounds):
        names = list(contenders) if i % 2 == 0 else list(contenders)[::-1]
        for name in names:
            _same_draws(trainer, gen, seed + 1 + i)
            elapsed = timed(contenders[name])
            if i >= warmup:
                times[name].append(elapsed)
    return {name: statistics.median(values) * 1e3 for name, values in times.items()}


def paper_budget(env: str, trainer: PEARLTrainer) -> dict[str, int]:
    """The gradient steps of a paper-budget run of ``env``, as ``PEARLTrainer.train`` loops."""
    algo = compose_config([*PAPER, f"env={env}"]).algo
    episode_len = trainer.env_factory.episode_len
    settings = len(trainer.info.confounder_space.settings("train"))
    initial = episodes_for(algo.initial_steps, episode_len)
    pool = initial_pool_steps(settings, algo.tasks_per_iteration, initial, episode_len)
    per_iteration = trainer.frames_per_iteration  # built with the paper's prior and posterior steps
    iterations = math.ceil((algo.total_frames - pool) / per_iteration)
    return {
        "total_frames": algo.total_frames,
        "settings": settings,
        "pool": pool,
        "per_iteration": per_iteration,
        "iterations": iterations,
        "steps": iterations * algo.train_steps_per_iteration,
    }
