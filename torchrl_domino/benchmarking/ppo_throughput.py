"""A PPO run's collection and evaluation, as timed by ``benchmarks/ppo_throughput.py``: the trainer, the
pipeline before today's vector env, and the physics floor, a hand-written gymnasium loop that acts with
the trainer's own policy (:class:`GymnasiumLoop`).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import Compose, ParallelEnv, RewardSum, SerialEnv, TransformedEnv
from torchrl.modules import ProbabilisticActor

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.train import build_trainer
from torchrl_domino.training import PPOTrainer
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.envs import make_env
from torchrl_domino.training.ppo.update import checked_step
from torchrl_domino.transforms import ContextTransform
from torchrl_domino.transitions import transitions_into

EVAL_EVERY = 10_000  # App. D.2: an evaluation every 10,000 collected frames


def build_ppo_trainer(
    env: str, run_dir: Path, num_envs: int = 2, recipe: str = "ppo_domino", overrides: tuple[str, ...] = ()
) -> PPOTrainer:
    """A PPO+DOMINO trainer (``recipe``) with the paper's PPO settings and ``num_envs`` copies collecting;
    a short encoder pre-training (its weights do not change what a step costs); ``overrides``: more
    config overrides."""
    cfg = compose_config(
        [
            f"recipe={recipe}",
            f"env={env}",
            f"env.num_envs={num_envs}",
            "logger=none",
            "progress=false",
            "pretrain.episodes=4",
            "pretrain.epochs=1",
            "pretrain.episodes_per_setting=1",
            *overrides,
        ]
    )
    return build_trainer(cfg, run_dir)


def torchrl_actor(actor: ProbabilisticActor) -> ProbabilisticActor:
    """TorchRL's own ``ProbabilisticActor`` over ``actor``'s network (the same parameters), its TanhNormal
    built at every call: the policy call before :class:`~torchrl_domino.modules.TanhNormalActor`."""
    sampler = actor.module[-1]
    return ProbabilisticActor(
        actor.module[0],
        in_keys=sampler.in_keys,
        spec=actor.spec[sampler.out_keys[0]],
        distribution_class=sampler.distribution_class,
        distribution_kwargs=sampler.distribution_kwargs,
        return_log_prob=True,
    )


# -- the pipeline before the vector env --------------------------------------------------------------
def before_collection_env(trainer: PPOTrainer) -> TransformedEnv:
    factory = trainer.env_factory
    workers = factory.num_envs
    make = partial(make_env, factory.env_id, factory.episode_len, factory.history_len, "train")
    batched = ParallelEnv(
        workers,
        make,
        create_env_kwargs=[{"settings_shard": (i, workers)} for i in range(workers)],
        mp_start_method="fork",
    )
    return TransformedEnv(batched, Compose(ContextTransform(trainer.encoder), RewardSum()))


def before_evaluation_env(trainer: PPOTrainer) -> TransformedEnv:
    factory = trainer.env_factory
    settings = [*trainer.evaluated_settings["train"], *trainer.evaluated_settings["test"]]
    make = partial(make_env, factory.env_id, factory.episode_len, factory.history_len)
    serial = SerialEnv(len(settings), [partial(make, settings=dict(s)) for s in settings])
    return TransformedEnv(serial, ContextTransform(trainer.encoder))


# -- the physics floor ----------------------------------------------------------------------------------
class GymnasiumLoop:
    """``num_envs`` gymnasium envs stepped by hand, the same encoder and actor networks on raw tensors."""

    def __init__(self, trainer: PPOTrainer, settings: list[dict] | None, seed: int) -> None:
        factory = trainer.env_factory
        self.settings = settings  # None: random train settings per episode
        count = len(settings) if settings is not None else factory.num_envs
        self.envs = [gym.make(factory.env_id, max_episode_steps=factory.episode_len) for _ in range(count)]
        self.space = self.envs[0].unwrapped.confounder_space
        self.rng = np.random.default_rng(seed)
        self.encoder = trainer.encoder.module  # ContextEncoderNet: (history, mask) -> context
        self.gaussian = trainer.actor.module[0].module  # (observation, context) -> (loc, scale)
        info = trainer.info
        self.low = torch.tensor(info.action_low)
        self.high = torch.tensor(info.action_high)
        dim = 2 * info.obs_dim + info.act_dim
        self.history = np.zeros((count, factory.history_len, dim), dtype=np.float32)
        self.mask = np.zeros((count, factory.history_len), dtype=bool)
        self.obs = np.stack([self._reset(i, seed + i) for i in range(count)])

    def _reset(self, index: int, seed: int | None = None) -> np.ndarray:
        env = self.envs[index]
        if self.settings is None:
            candidates = self.space.settings("train")
            env.unwrapped.set_confounders(candidates[int(self.rng.integers(len(candidates)))])
        else:
            env.unwrapped.set_confounders(self.settings[index])
        self.history[index] = 0
        self.mask[index] = False
        return env.reset(seed=seed)[0].astype(np.float32)

    @torch.no_grad()
    def act(self, deterministic: bool) -> tuple[np.ndarray, torch.Tensor]:
        obs = torch.from_numpy(self.obs)
        context = self.encoder(torch.from_numpy(self.history), torch.from_numpy(self.mask))
        loc, scale = self.gaussian(obs, context)
        pre_tanh = loc if deterministic else loc + scale * torch.randn_like(loc)
        squashed = torch.tanh(pre_tanh)
        half_range = (self.high - self.low) / 2
        action = self.low + (squashed + 1) * half_range
        log_prob = (
            -((pre_tanh - loc) ** 2) / (2 * scale**2)
            - scale.log()
            - math.log(math.sqrt(2 * math.pi))
            - torch.log(half_range * (1 - squashed**2) + 1e-6)
        ).sum(-1)
        return action.numpy(), log_prob

    def run(self, steps: int, deterministic: bool = False) -> float:
        """Seconds for ``steps`` steps of every env (each resets when its episode ends)."""
        start = time.perf_counter()
        for _ in range(steps):
            actions, _ = self.act(deterministic)
            for i, env in enumerate(self.envs):
                next_obs, _, terminated, truncated, _ = env.step(actions[i])
                next_obs = next_obs.astype(np.float32)
                self.history[i, :-1] = self.history[i, 1:]
                transitions_into(self.history[i, -1], self.obs[i], actions[i].astype(np.float32), next_obs)
                self.mask[i, :-1] = self.mask[i, 1:]
                self.mask[i, -1] = True
                self.obs[i] = self._reset(i) if terminated or truncated else next_obs
        return time.perf_counter() - start


# -- one round per contender ------------------------------------------------------------------------
def collector_round(env, actor, frames_per_batch: int) -> Callable[[], float]:
    """Seconds for one batch of ``frames_per_batch`` frames from a persistent ``Collector``."""
    collector = Collector(
        env, actor, frames_per_batch=frames_per_batch, total_frames=-1, auto_register_policy_transforms=False
    )
    batches = iter(collector)
    next(batches)  # the first batch pays the reset and the warm-up

    def run() -> float:
        start = time.perf_counter()
        next(batches)
        return time.perf_counter() - start

    return run


def collect_batch(trainer: PPOTrainer) -> TensorDictBase:
    """One batch of ``trainer.frames_per_batch`` frames, collected as the trainer collects."""
    collector = Collector(
        trainer.collection_env(),
        trainer.actor,
        frames_per_batch=trainer.frames_per_batch,
        total_frames=trainer.frames_per_batch,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector))
    collector.shutdown(close_env=False)
    return batch


def update_round(
    trainer: PPOTrainer,
    batch: TensorDictBase | None = None,
    forward_path: str | None = None,
    compiled: bool = False,
) -> Callable[[], float]:
    """CPU seconds of this process for one PPO update (GAE, epochs × minibatches of Adam) on one collected
    batch, with the loss's ``forward_path`` (``IterationKLPENPPOLoss``; ``None``: the trainer's);
    ``compiled``: its faster forward through ``torch.compile`` (the first call pays the compilation).
    ``run.wall`` collects the wall-clock seconds of each call. CPU time, because on a machine shared with
    other runs the wall clock of a one-thread update measures the scheduler as much as the update."""
    batch = collect_batch(trainer) if batch is None else batch
    loss = trainer.loss_module
    default = getattr(loss, "forward_path", None)
    fast_forward = torch.compile(loss.fast_forward) if compiled else None

    def run() -> float:
        if forward_path is not None:
            loss.forward_path = forward_path
        if compiled:
            loss.fast_forward = fast_forward  # an instance attribute over the method
        data = batch.clone()  # the update writes into its batch
        start, cpu = time.perf_counter(), time.process_time()
        trainer.update(data)
        run.wall.append(time.perf_counter() - start)
        seconds = time.process_time() - cpu
        if forward_path is not None:
            loss.forward_path = default
        if compiled:
            del loss.fast_forward
        return seconds

    run.wall = []

    return run


def plain_update_round(trainer: PPOTrainer, batch: TensorDictBase) -> Callable[[], float]:
    """CPU seconds for :class:`PlainPPOUpdate`'s update of a copy of ``trainer``'s networks on ``batch``
    (``run.wall``: wall-clock, as :func:`update_round`)."""
    plain = PlainPPOUpdate(trainer)
    data = plain_batch(batch)

    def run() -> float:
        start, cpu = time.perf_counter(), time.process_time()
        plain.update(data)
        run.wall.append(time.perf_counter() - start)
        return time.process_time() - cpu

    run.wall = []

    return run


def evaluation_round(trainer: PPOTrainer, env) -> Callable[[], float]:
    def run() -> float:
        start = time.perf_counter()
        trainer.evaluate_policy(
            env, trainer.actor, trainer.evaluated_settings["train"], trainer.evaluated_settings["test"]
        )
        return time.perf_counter() - start

    return run


# -- the update against plain PyTorch ---------------------------------------------------------------
LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def plain_batch(batch: TensorDictBase) -> dict[str, torch.Tensor]:
    """The tensors of a collected batch ``[W, T]`` that the plain update reads (no tensordict)."""
    data = {
        "observation": batch["observation"],
        "next_observation": batch["next", "observation"],
        "action": batch["action"],
        "action_log_prob": batch["action_log_prob"],
        "loc": batch["loc"],
        "scale": batch["scale"],
        "reward": batch["next", "reward"],
        "done": batch["next", "done"],
        "terminated": batch["next", "terminated"],
    }
    if batch.get("context", None) is not None:
        data["context"] = batch["context"]
        data["next_context"] = batch["next", "context"]
    return {key: value.clone() for key, value in data.items()}


class _PlainMLP:
    """A :class:`~torchrl_domino.modules.ContextConditionedMLP` as tensors: its running input
    normaliser (plain torch, copied) and its linear layers' weights (copied, tanh between them)."""

    def __init__(self, net: torch.nn.Module) -> None:
        self.norm = copy.deepcopy(net.input_norm)
        self.context_size = net.context_size
        linears = [m for m in net.mlp if isinstance(m, torch.nn.Linear)]
        self.layers = [
            (m.weight.detach().clone().requires_grad_(), m.bias.detach().clone().requires_grad_())
            for m in linears
        ]

    def parameters(self) -> list[torch.Tensor]:
        return [p for layer in self.layers for p in layer]

    def inputs(self, observation: torch.Tensor, context: torch.Tensor | None) -> torch.Tensor:
        return torch.cat([observation, context.flatten(-2)], -1) if self.context_size else observation

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if self.norm is not None:
            x = ((x - self.norm.mean) / self.norm.std).clamp(-self.norm.clip, self.norm.clip)
        for i, (weight, bias) in enumerate(self.layers):
            x = torch.nn.functional.linear(x, weight, bias)
            if i < len(self.layers) - 1:
                x = torch.tanh(x)
        return x


class PlainPPOUpdate:
    """The trainer's ``update`` written out in plain PyTorch on tensors, from a copy of its weights:
    the yardstick of ``update_ratio_vs_plain``.

    The same steps and numbers as :meth:`PPOTrainer.update`: the rewards divided by the return's running
    std (a copy of the trainer's ``ReturnScaler``, plain torch), GAE (λ-return, advantages standardised
    as TorchRL's ``average_gae``), ``epochs`` passes of minibatches in the order the trainer's
    ``SamplerWithoutReplacement`` draws them (a copy of its generator), each an Adam step (the same
    settings) on TorchRL's ``KLPENPPOLoss`` as ``IterationKLPENPPOLoss`` computes it, with the gradients
    clipped as the trainer clips them; then the iteration's KL, λ's adaptation and the input normalisers'
    update. The loss, term by term as TorchRL computes it for a ``TanhNormal`` actor:

    * ``loss_objective = −mean(exp(log π(a) − log π_old(a)) Â − β KL[N_old ‖ N])``: log π(a) of the
      stored action through the inverse of the (clamped) tanh and the affine map to the bounds; the KL is
      the Gaussians' before the tanh, closed form (TorchRL finds it registered for the pair);
    * ``loss_entropy = −entropy_coeff · mean(−log π(ã))``, ã one reparameterised draw (TanhNormal has no
      closed-form entropy, so TorchRL samples one);
    * ``loss_critic = mean(smooth_l1(V(s), target))`` (TorchRL's default ``critic_coeff`` 1).
    """

    def __init__(self, trainer: PPOTrainer) -> None:
        loss = trainer.loss_module
        gaussian = trainer.actor.module[0].module  # (observation, context) -> (loc, scale)
        self.actor = _PlainMLP(gaussian.net)
        self.critic = _PlainMLP(trainer.critic.module)
        mapping = gaussian.split.scale_mapping  # tensordict's biased_softplus
        self.scale_bias, self.scale_min, self.scale_lb = (
            mapping.bias,
            mapping.min_val,
            gaussian.split.scale_lb,
        )
        spec = trainer.collection_env().action_spec_unbatched.space
        self.half_range = (spec.high - spec.low) / 2
        self.middle = (spec.high + spec.low) / 2
        self.log_half_range = self.half_range.abs().log()
        self.eps = torch.finfo(torch.float32).resolution  # TorchRL's safe tanh clamps to ±(1 − eps)
        self.entropy_coeff = float(loss.entropy_coeff)
        self.beta = float(loss.beta)
        self.dtarg, self.increment, self.decrement = loss.dtarg, loss.increment, loss.decrement
        self.beta_min, self.beta_max = loss.beta_min, loss.beta_max
        self.gamma, self.lmbda = float(trainer.advantage.gamma), float(trainer.advantage.lmbda)
        self.return_scaler = copy.deepcopy(trainer.return_scaler)
        self.epochs = trainer.epochs
        self.batch_size = trainer.minibatch_buffer.batch_size
        self.generator = torch.Generator().manual_seed(0)
        self.generator.set_state(trainer.minibatch_generator.get_state())
        self.max_grad_norm = trainer.max_grad_norm
        group = trainer.optimizer.param_groups[0]
        self.parameters = self.actor.parameters() + self.critic.parameters()
        self.optimizer = torch.optim.Adam(
            self.parameters, lr=group["lr"], betas=group["betas"], eps=group["eps"]
        )

    # -- the pieces --------------------------------------------------------------------------------
    def gaussian(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """π's Gaussian before the tanh from the actor's input ``x``: ``(loc, scale)``."""
        loc, scale = self.actor(x).chunk(2, -1)
        scale = (torch.nn.functional.softplus(scale + self.scale_bias) + self.scale_min).clamp_min(
            self.scale_lb
        )
        return loc, scale

    def log_prob(self, action: torch.Tensor, loc: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        """log π(action) of the TanhNormal(loc, scale) in the action bounds, summed over the action."""
        squashed = ((action - self.middle) / self.half_range).clamp(-1 + self.eps, 1 - self.eps)
        pre_tanh = squashed.atanh()
        return self._log_prob_pre_tanh(pre_tanh, loc, scale)

    def _log_prob_pre_tanh(
        self, pre_tanh: torch.Tensor, loc: torch.Tensor, scale: torch.Tensor
    ) -> torch.Tensor:
        normal = -((pre_tanh - loc) ** 2) / (2 * scale**2) - scale.log() - LOG_SQRT_2PI
        log_det = 2.0 * (math.log(2.0) - pre_tanh - torch.nn.functional.softplus(-2.0 * pre_tanh))
        return (normal - (log_det + self.log_half_range)).sum(-1)

    @staticmethod
    def kl(loc_old, scale_old, loc, scale) -> torch.Tensor:
        """KL[N(loc_old, scale_old) ‖ N(loc, scale)], summed over the action."""
        var_ratio = (scale_old / scale).pow(2)
        t1 = ((loc_old - loc) / scale).pow(2)
        return (0.5 * (var_ratio + t1 - 1 - var_ratio.log())).sum(-1)

    def prepare(self, data: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Reward scaling and GAE on a batch ``[W, T]``; the frames flattened ``[W·T]`` with the actor's
        and the critic's inputs, the advantage and the value target."""
        reward, done = data["reward"], data["done"]
        if self.return_scaler is not None:
            reward = self.return_scaler(reward, done)
        context, next_context = data.get("context"), data.get("next_context")
        with torch.no_grad():
            value = self.critic(self.critic.inputs(data["observation"], context))
            next_value = self.critic(self.critic.inputs(data["next_observation"], next_context))
            not_done = (~done).float()
            delta = reward + self.gamma * (~data["terminated"]).float() * next_value - value
            discount = self.lmbda * self.gamma * not_done
            advantage = torch.empty_like(delta)
            running = torch.zeros_like(delta[:, 0])
            for t in reversed(range(delta.shape[1])):
                running = delta[:, t] + discount[:, t] * running
                advantage[:, t] = running
            target = advantage + value
            advantage = (advantage - advantage.mean()) / advantage.std().clamp_min(1e-4)
        frames = reward.shape[0] * reward.shape[1]
        flat = {
            "actor_input": self.actor.inputs(data["observation"], context),
            "critic_input": self.critic.inputs(data["observation"], context),
            "action": data["action"],
            "log_prob_old": data["action_log_prob"],
            "loc_old": data["loc"],
            "scale_old": data["scale"],
            "advantage": advantage,
            "target": target,
            "value": value,
        }
        return {key: value.reshape(frames, *value.shape[2:]) for key, value in flat.items()}

    def losses(
        self, flat: dict[str, torch.Tensor], index: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """The KL-penalty PPO loss's terms on the frames ``index`` of ``flat`` (all: ``None``)."""
        mb = flat if index is None else {key: value[index] for key, value in flat.items()}
        loc, scale = self.gaussian(mb["actor_input"])
        log_weight = self.log_prob(mb["action"], loc, scale) - mb["log_prob_old"]
        kl = self.kl(mb["loc_old"], mb["scale_old"], loc, scale)
        objective = -(log_weight.exp() * mb["advantage"][:, 0] - self.beta * kl).mean()
        # one reparameterised draw of the TanhNormal, scored on its pre-tanh value (TorchRL's MC entropy)
        pre_tanh = loc + torch.empty_like(loc).normal_() * scale
        entropy = -self._log_prob_pre_tanh(pre_tanh, loc, scale)
        value = self.critic(mb["critic_input"])
        critic = torch.nn.functional.smooth_l1_loss(mb["target"], value, reduction="none").mean()
        return {
            "loss_objective": objective,
            "loss_entropy": -self.entropy_coeff * entropy.mean(),
            "loss_critic": critic,
            "kl": kl.detach().mean(),
            "entropy": entropy.detach().mean(),
        }

    def step(self, loss: torch.Tensor) -> None:
        """The trainer's checked and clipped Adam step."""
        if not bool(torch.isfinite(loss)):
            raise FloatingPointError(f"the plain PPO loss became {float(loss.detach())}")
        self.optimizer.zero_grad()
        loss.backward()
        if self.max_grad_norm is not None:
            torch.nn.utils.clip_grad_norm_(self.parameters, self.max_grad_norm)
        self.optimizer.step()

    def update(self, data: dict[str, torch.Tensor]) -> dict[str, float]:
        """One update on a batch from :func:`plain_batch`; the mean losses, the iteration's KL and the
        new λ."""
        flat = self.prepare(data)
        frames = flat["advantage"].shape[0]
        sums: dict[str, float] = {}
        steps = 0
        for _ in range(self.epochs):
            order = torch.randperm(frames, generator=self.generator)
            for start in range(0, frames, self.batch_size):
                out = self.losses(flat, order[start : start + self.batch_size])
                self.step(out["loss_objective"] + out["loss_entropy"] + out["loss_critic"])
                steps += 1
                for key, value in out.items():
                    sums[key] = sums.get(key, 0.0) + float(value.detach())
        # the sampler draws the next pass's permutation as a pass ends: the generator stays in step
        torch.randperm(frames, generator=self.generator)
        with torch.no_grad():
            loc, scale = self.gaussian(flat["actor_input"])
            kl = float(self.kl(flat["loc_old"], flat["scale_old"], loc, scale).mean())
        if kl > self.dtarg * 1.5:
            self.beta *= self.increment
        elif kl < self.dtarg / 1.5:
            self.beta *= self.decrement
        self.beta = min(max(self.beta, self.beta_min), self.beta_max)
        for net, key in ((self.actor, "actor_input"), (self.critic, "critic_input")):
            if net.norm is not None:
                net.norm.update(flat[key])
        return {f"train/{key}": total / steps for key, total in sums.items()} | {
            "train/kl_iteration": kl,
            "train/kl_coeff": self.beta,
        }


def _max_difference(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    return max(float((a[key].detach() - b[key].detach()).abs().max()) for key in a)


def compare_with_plain(trainer: PPOTrainer, batch: TensorDictBase, seed: int = 0) -> dict[str, float]:
    """The largest absolute differences between ``trainer``'s update and :class:`PlainPPOUpdate`'s on
    ``batch`` ``[W, T]``: after one minibatch (``step_*``: GAE's advantages and targets, the loss terms,
    the parameters after one Adam step) and after a whole update (``update_*``: the parameters, the
    input normalisers' statistics, the logged scalars). ``trainer`` is left as it was."""
    loss_module = trainer.loss_module
    snapshot = (
        copy.deepcopy(loss_module.state_dict()),
        copy.deepcopy(trainer.optimizer.state_dict()),
        trainer.minibatch_generator.get_state(),
        copy.deepcopy(trainer.return_scaler),
    )

    def restore() -> None:
        loss_module.load_state_dict(copy.deepcopy(snapshot[0]))
        trainer.optimizer.load_state_dict(copy.deepcopy(snapshot[1]))
        trainer.minibatch_generator.set_state(snapshot[2])
        trainer.return_scaler = copy.deepcopy(snapshot[3])

    def ours_parameters() -> dict[str, torch.Tensor]:
        params = [p for group in trainer.optimizer.param_groups for p in group["params"]]
        return {str(i): p for i, p in enumerate(params)}

    def plain_parameters(plain: PlainPPOUpdate) -> dict[str, torch.Tensor]:
        return {str(i): p for i, p in enumerate(plain.parameters)}

    differences: dict[str, float] = {}
    data = plain_batch(batch)
    # one minibatch: the trainer's reward scaling, GAE and loss, one checked Adam step
    plain = PlainPPOUpdate(trainer)
    ours = batch.clone()
    if trainer.return_scaler is not None:
        ours.set(("next", "reward"), trainer.return_scaler(ours["next", "reward"], ours["next", "done"]))
    with torch.no_grad():
        trainer.advantage(ours)
    flat = ours.reshape(-1)
    plain_flat = plain.prepare(data)
    differences["step_advantage"] = float((flat["advantage"] - plain_flat["advantage"]).abs().max())
    differences["step_value_target"] = float((flat["value_target"] - plain_flat["target"]).abs().max())
    index = torch.randperm(flat.numel(), generator=plain.generator)[: plain.batch_size]
    torch.manual_seed(seed)
    out = loss_module(flat[index])
    loss = sum(value for key, value in out.items() if key.startswith("loss_"))
    checked_step(trainer.optimizer, loss, trainer.max_grad_norm, "in compare_with_plain")
    torch.manual_seed(seed)
    plain_out = plain.losses(plain_flat, index)
    plain.step(plain_out["loss_objective"] + plain_out["loss_entropy"] + plain_out["loss_critic"])
    for key, value in plain_out.items():
        differences[f"step_{key}"] = float((out[key].detach().mean() - value.detach()).abs())
    differences["step_parameters"] = _max_difference(ours_parameters(), plain_parameters(plain))
    restore()
    # a whole update
    plain = PlainPPOUpdate(trainer)
    torch.manual_seed(seed)
    scalars = trainer.update(batch.clone())
    torch.manual_seed(seed)
    plain_scalars = plain.update(data)
    differences["update_parameters"] = _max_difference(ours_parameters(), plain_parameters(plain))
    norms = [(trainer.actor.module[0].module.net.input_norm, plain.actor.norm),
             (trainer.critic.module.input_norm, plain.critic.norm)]  # fmt: skip
    differences["update_input_norms"] = (
        max(
            float((a.mean - b.mean).abs().max() + (a.std - b.std).abs().max())
            for a, b in norms
            if a is not None
        )
        if norms[0][0] is not None
        else 0.0
    )
    differences["update_scalars"] = max(abs(scalars[key] - value) for key, value in plain_scalars.items())
    restore()
    return differences
