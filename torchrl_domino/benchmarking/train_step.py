"""One gradient step of Algorithm 1 in plain PyTorch (:class:`PlainStep`), to check and time our
``ContextModelUpdater`` against, with InfoNCE's negatives sampled (the paper's form) and in-batch; the
batches, the model build, the agreement check and the timers. ``benchmarks/train_step.py`` is its
command line.
"""

from __future__ import annotations

import contextlib
import copy
import math
import queue
import statistics
import threading
import time
from collections.abc import Callable, Iterator
from functools import partial

import torch
import torch.nn.functional as F  # noqa: N812  (the conventional alias)
from tensordict import TensorDict, TensorDictBase
from torch import Tensor, nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino import keys
from torchrl_domino.data import ContextBatchSampler
from torchrl_domino.modules import ContextEncoder
from torchrl_domino.modules.history_bodies import FlatHistoryBody, SetHistoryBody
from torchrl_domino.objectives import ContextModel, build_context_model
from torchrl_domino.objectives.cross_estimators import floored
from torchrl_domino.objectives.sub_batches import encode_sub_batches
from torchrl_domino.training import ContextModelUpdater, fit_normalizers
from torchrl_domino.training.envs import env_info

BATCH, NEGATIVES, HISTORY, FUTURE, LR = 128, 15, 10, 5, 1e-4


FORMS = ("sampled", "in_batch")  # DecomposedInfoNCELoss(negatives=): the paper's (today's) and the new


TRAJECTORIES, STEPS = 20, 200


# ---------------------------------------------------------------------------------------------- data
def replay_buffer(
    obs_dim: int, act_dim: int, num_confounders: int, seed: int, trajectories: int = TRAJECTORIES
) -> TensorDictReplayBuffer:
    """``trajectories`` random trajectories of 200 steps, two per setting, in the recipes' layout."""
    gen = torch.Generator().manual_seed(seed)
    n = trajectories * STEPS
    obs = torch.randn(n, obs_dim, generator=gen)
    data = TensorDict(
        {
            keys.OBSERVATION: obs,
            keys.ACTION: torch.rand(n, act_dim, generator=gen) * 2 - 1,
            ("next", keys.OBSERVATION): obs + 0.1 * torch.randn(n, obs_dim, generator=gen),
            keys.TRAJ_IDS: torch.arange(trajectories).repeat_interleave(STEPS),
            keys.SETTING_ID: (torch.arange(trajectories) // 2).repeat_interleave(STEPS),
            keys.CONFOUNDERS: torch.randn(n, num_confounders, generator=gen),
        },
        batch_size=[n],
    )
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(n))
    buffer.extend(data)
    return buffer


def raw_batch(batch: TensorDictBase) -> dict[str, Tensor]:
    """The tensors the plain step reads, pulled out of the sampler's tensordict (not timed)."""
    names = {
        "history": keys.HISTORY,
        "positive": keys.POSITIVE,
        "negatives": keys.NEGATIVES,
        "same": keys.SAME_EPISODE,
        "others": keys.OTHER_EPISODES,
    }
    out = {}
    for name, key in names.items():
        sub = batch if key == keys.HISTORY else batch.get(key)
        out[name] = sub.get(keys.HISTORY)
        out[f"{name}_mask"] = sub.get(keys.HISTORY_MASK)
    out["setting"], out["traj"] = batch.get(keys.SETTING_ID), batch.get(keys.TRAJ_IDS)
    out["positive_setting"] = batch.get((keys.POSITIVE, keys.SETTING_ID))
    window = batch.get(keys.WINDOW)
    out["obs"] = window.get(keys.OBSERVATION)
    out["action"] = window.get(keys.ACTION)
    out["next_obs"] = window.get(keys.NEXT_OBSERVATION)
    return out


# ---------------------------------------------------------------------------------------------- plain
def _layers(module: nn.Module) -> list[tuple[Tensor, Tensor]]:
    return [(m.weight, m.bias) for m in module.modules() if isinstance(m, nn.Linear)]


def _mlp(x: Tensor, layers: list[tuple[Tensor, Tensor]], act: Callable, last: bool = False) -> Tensor:
    for i, (weight, bias) in enumerate(layers):
        x = F.linear(x, weight, bias)
        if last or i < len(layers) - 1:
            x = act(x)
    return x


def plain_body(body: nn.Module) -> Callable[[Tensor, Tensor], Tensor]:
    """The history body as a closure over its parameters: ``[*, H, D], [*, H] -> [*, out]``."""
    mean, std = body.normalizer.mean, body.normalizer.std
    if isinstance(body, FlatHistoryBody):
        layers = _layers(body.mlp)

        def flat(history: Tensor, mask: Tensor) -> Tensor:
            slots = (history - mean) / std * mask.unsqueeze(-1)
            x = torch.cat([slots.flatten(-2), mask.float()], dim=-1)
            return _mlp(x, layers, F.relu)

        return flat
    if not isinstance(body, SetHistoryBody) or body.pooling != "mean":
        raise ValueError(f"no plain version of {type(body).__name__}")
    phi, rho = _layers(body.phi), _layers(body.rho)

    def pooled(history: Tensor, mask: Tensor) -> Tensor:
        valid = mask.float()
        features = _mlp((history - mean) / std, phi, F.relu)
        weights = valid / valid.sum(-1, keepdim=True).clamp_min(1.0)
        pool = (weights.unsqueeze(-1) * features).sum(-2)
        x = F.relu(torch.cat([pool, valid.sum(-1, keepdim=True).log1p()], dim=-1))
        return _mlp(x, rho, F.relu)

    return pooled


def _info_nce(query: Tensor, positive: Tensor, negatives: Tensor, temperature: float) -> Tensor:
    candidates = F.normalize(torch.cat([positive.unsqueeze(-2), negatives], dim=-2), dim=-1)
    logits = (candidates @ F.normalize(query, dim=-1).unsqueeze(-1)).squeeze(-1) / temperature
    return logits[..., 0] - torch.logsumexp(logits, dim=-1) + math.log(candidates.shape[-2])


def _in_batch_info_nce(
    query: Tensor, positive: Tensor, pool: Tensor, is_negative: Tensor, temperature: float
) -> Tensor:
    """``[*, B]``: row b's positive against the pool's rows b' with ``is_negative[b, b']``."""
    query = F.normalize(query, dim=-1)
    positive_logit = (query * F.normalize(positive, dim=-1)).sum(-1) / temperature
    logits = query @ F.normalize(pool, dim=-1).transpose(-2, -1) / temperature
    logits = logits.masked_fill(~is_negative, float("-inf"))
    lse = torch.logsumexp(torch.cat([positive_logit.unsqueeze(-1), logits], dim=-1), dim=-1)
    return positive_logit - lse + (1 + is_negative.sum(-1)).log()


class PlainStep:
    """The same update, written out on raw tensors over a copy of ``model``'s parameters."""

    def __init__(self, model: ContextModel) -> None:
        self.in_batch = not model.loss.infonce_loss.reads_sampled_negatives
        model = copy.deepcopy(model)
        self.encoder = model.context_encoder.module
        self.num_contexts, self.context_dim = self.encoder.num_contexts, self.encoder.context_dim
        self.g = plain_body(self.encoder.body)
        self.h = plain_body(model.trajectory_encoder.module.body)
        net = model.dynamics.module
        self.net = net
        self.trunk, self.heads = _layers(net.core.trunk), net.core.heads
        infonce = model.loss.infonce_loss
        self.tau_t, self.tau_c = infonce.trajectory_temperature, infonce.context_temperature
        encoder_params = [*model.context_encoder.parameters(), *model.trajectory_encoder.parameters()]
        self.encoder_opt = torch.optim.Adam(encoder_params, lr=LR)
        self.dynamics_opt = torch.optim.Adam(net.parameters(), lr=LR)

    def context(self, history: Tensor, mask: Tensor) -> Tensor:
        return self.g(history, mask).unflatten(-1, (self.num_contexts, self.context_dim))

    def infonce(self, b: dict[str, Tensor]) -> Tensor:
        return self.in_batch_infonce(b) if self.in_batch else self.sampled_infonce(b)

    def in_batch_infonce(self, b: dict[str, Tensor]) -> Tensor:
        """Both terms with the other anchors' positives / contexts as negatives (``in_batch``)."""
        context = self.context(b["history"], b["history_mask"]).transpose(0, 1)  # [N, B, m]
        positive = self.h(b["positive"], b["positive_mask"])  # [B, m]
        eye = torch.eye(positive.shape[0], dtype=torch.bool)
        other_setting = (b["setting"].unsqueeze(1) != b["positive_setting"].unsqueeze(0)) & ~eye
        trajectory = _in_batch_info_nce(context, positive, positive, other_setting, self.tau_t)  # [N, B]
        same = self.context(b["same"], b["same_mask"]).transpose(0, 1)  # [N, B, m]
        other_episode = (b["traj"].unsqueeze(1) != b["traj"].unsqueeze(0)) & ~eye
        n = context.shape[0]
        cross = _in_batch_info_nce(
            context.unsqueeze(1), same.unsqueeze(0), context.unsqueeze(0), other_episode, self.tau_c
        ).permute(2, 0, 1) * ~torch.eye(n, dtype=torch.bool)  # [B, N, N]
        cross = cross * (cross.detach().mean(0) > 0)  # the floor
        return (-trajectory.sum(0) + cross.sum((-2, -1))).mean()

    def sampled_infonce(self, b: dict[str, Tensor]) -> Tensor:
        context = self.context(b["history"], b["history_mask"])  # [B, N, m]
        batch, n, m = context.shape
        positive = self.h(b["positive"], b["positive_mask"])  # [B, m]
        negatives = self.h(b["negatives"], b["negatives_mask"])  # [B, K-1, m]
        trajectory = _info_nce(
            context,
            positive.unsqueeze(1).expand(batch, n, m),
            negatives.unsqueeze(1).expand(batch, n, *negatives.shape[1:]),
            self.tau_t,
        )
        same = self.context(b["same"], b["same_mask"])  # [B, N, m]
        others = self.context(b["others"], b["others_mask"])  # [B, K-1, N, m]
        pairs = (batch, n, n, m)
        cross = _info_nce(
            context.unsqueeze(2).expand(pairs),
            same.unsqueeze(1).expand(pairs),
            others.permute(0, 2, 1, 3).unsqueeze(1).expand(batch, n, n, *others.shape[1:2], m),
            self.tau_c,
        ) * ~torch.eye(n, dtype=torch.bool)
        cross = cross * (cross.detach().mean(0) > 0)  # the floor
        return (-trajectory.sum(-1) + cross.sum((-2, -1))).mean()

    def prediction(self, b: dict[str, Tensor]) -> Tensor:
        net, obs = self.net, b["obs"]
        context = self.context(b["history"], b["history_mask"]).flatten(-2).unsqueeze(1)  # [B, 1, N·m]
        x = (torch.cat([obs, b["action"]], dim=-1) - net.input_normalizer.mean) / net.input_normalizer.std
        x = torch.cat([x, context.expand(*x.shape[:-1], -1)], dim=-1)
        out = self.heads(_mlp(x, self.trunk, F.silu, last=True)).unflatten(-1, (-1, 2, obs.shape[-1]))
        mean, raw = out.unbind(-2)  # [B, F, K, o]
        core = net.core
        log_var = core.max_log_var - F.softplus(core.max_log_var - raw)
        log_var = core.min_log_var + F.softplus(log_var - core.min_log_var)
        target = (b["next_obs"] - obs - net.delta_normalizer.mean) / net.delta_normalizer.std
        nll = (0.5 * ((mean - target.unsqueeze(-2)) ** 2 * torch.exp(-log_var) + log_var)).mean((-1, 1))
        best = nll.gather(-1, nll.detach().argmin(-1, keepdim=True)).mean()  # multiple choice
        return best + 0.01 * (core.max_log_var.sum() - core.min_log_var.sum())

    def step(self, b: dict[str, Tensor]) -> None:
        self.encoder_opt.zero_grad()
        self.infonce(b).backward()
        self.encoder_opt.step()
        self.encoder_opt.zero_grad()
        self.dynamics_opt.zero_grad()
        self.prediction(b).backward()
        self.encoder_opt.step()
        self.dynamics_opt.step()


# ---------------------------------------------------------------------------------------------- run
def build(
    env: str, encoder: str, seed: int, trajectories: int = TRAJECTORIES, negatives: str = "sampled"
) -> tuple[ContextModel, ContextBatchSampler]:
    """The DOMINO model (the same initial weights for either ``negatives`` form) and a sampler."""
    info = env_info(f"domino_envs/{env}")
    torch.manual_seed(seed)
    factory = partial(ContextEncoder, history_len=HISTORY, context_dim=10, architecture=encoder)
    num_confounders = len(info.confounder_space.names)
    model = build_context_model(
        "domino",
        info.obs_dim,
        info.act_dim,
        num_confounders,
        encoder_factory=factory,
        negatives=negatives,
    )
    buffer = replay_buffer(info.obs_dim, info.act_dim, num_confounders, seed, trajectories)
    fit_normalizers(model, buffer[: len(buffer)], HISTORY)
    return model, paper_sampler(buffer, seed)


def paper_sampler(
    buffer: TensorDictReplayBuffer, seed: int, draw_negatives: bool = True
) -> ContextBatchSampler:
    """Paper-sized DOMINO batches from ``buffer`` (``draw_negatives=False``: what ``in_batch`` reads)."""
    return ContextBatchSampler(
        buffer,
        history_len=HISTORY,
        future_len=FUTURE,
        num_negatives=NEGATIVES,
        batch_size=BATCH,
        generator=torch.Generator().manual_seed(seed),
        draw_negatives=draw_negatives,
    )


def check_agreement(model: ContextModel, plain: PlainStep, batch: TensorDictBase) -> float:
    """Largest |difference| between our and the plain losses from the same weights."""
    raw = raw_batch(batch)
    with torch.no_grad():
        ours = (
            model.loss.infonce_loss(batch)["loss_infonce"],
            model.loss.prediction_loss(batch)["loss_prediction"],
        )
        theirs = (plain.infonce(raw), plain.prediction(raw))
    return max(float((a - b).abs()) for a, b in zip(ours, theirs, strict=True))


def timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def measure(
    env: str, encoder: str, rounds: int, warmup: int, seed: int, trajectories: int, bf16: bool
) -> dict[str, float]:
    """Median ms a step of every contender, interleaved on the same (fully drawn) batches."""
    models = {form: build(env, encoder, seed, trajectories, form) for form in FORMS}
    sampler = models["sampled"][1]
    contenders: dict[str, Callable[[TensorDictBase, dict[str, Tensor]], object]] = {}
    first = sampler.sample()
    for form, (model, _) in models.items():
        plain = PlainStep(model)
        gap = check_agreement(model, plain, first)
        print(f"[{encoder}, {form}] ours and plain losses from the same weights differ by at most {gap:.2e}")
        if gap > 1e-3:
            raise SystemExit(f"the plain step does not compute our losses (gap {gap:.3g}): fix the benchmark")
        updater = ContextModelUpdater(model, LR)
        # each contender takes (tensordict batch, raw tensors) and uses the one it is written for
        contenders[f"{form} ours"] = lambda batch, raw, updater=updater: updater.step(batch)
        contenders[f"{form} plain"] = lambda batch, raw, plain=plain: plain.step(raw)
    if bf16:  # only where bf16 is native: elsewhere it would time torch's emulation
        model = copy.deepcopy(models["in_batch"][0])
        ours_bf16 = ContextModelUpdater(model, LR, compute_dtype="bfloat16")
        contenders["in_batch ours bf16"] = lambda batch, raw: ours_bf16.step(batch)
    times: dict[str, list[float]] = {name: [] for name in contenders}
    for i in range(warmup + rounds):
        batch = sampler.sample()
        raw = raw_batch(batch)
        for name, step in contenders.items():
            elapsed = timed(partial(step, batch, raw))
            if i >= warmup:
                times[name].append(elapsed)
    return {name: statistics.median(values) * 1e3 for name, values in times.items()}


class PhaseClock:
    """``with clock("name"):`` adds the block's wall time to the phase's list (when ``clock.on``)."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {}
        self.on = False

    @contextlib.contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        yield
        if self.on:
            self.times.setdefault(name, []).append(time.perf_counter() - start)

    def medians(self) -> dict[str, float]:
        return {name: statistics.median(values) * 1e3 for name, values in self.times.items()}


def profiled_step(
    model: ContextModel, updater: ContextModelUpdater, sampler: ContextBatchSampler, clock: PhaseClock
) -> None:
    """One step of ``updater`` taken apart into its phases, each timed by ``clock`` (the same math)."""
    loss, infonce = model.loss, model.loss.infonce_loss
    sampled = infonce.reads_sampled_negatives
    with clock("sampling"):
        batch = sampler.sample()
    g_names = ["anchor", keys.SAME_EPISODE, *([keys.OTHER_EPISODES] if sampled else [])]
    h_names = [keys.POSITIVE, *([keys.NEGATIVES] if sampled else [])]
    with clock("g_φ forward"):
        subs = {name: batch if name == "anchor" else batch.get(name) for name in g_names}
        context, same, *others = encode_sub_batches(infonce.context_encoder, subs)
    with clock("h_w forward"):
        positive, *negatives = encode_sub_batches(
            infonce.trajectory_encoder, {name: batch.get(name) for name in h_names}
        )
    with clock("InfoNCE math"):
        if sampled:
            trajectory = infonce.trajectory_terms(context, positive, negatives[0])
            cross = infonce.cross_terms(context, same, others[0])
        else:
            setting = batch.get(keys.SETTING_ID).unsqueeze(1)
            other_setting = setting != batch.get((keys.POSITIVE, keys.SETTING_ID)).unsqueeze(0)
            trajectory = infonce.in_batch_trajectory_terms(context, positive, other_setting)
            traj = batch.get(keys.TRAJ_IDS)
            cross = infonce.in_batch_cross_terms(context, same, traj.unsqueeze(1) != traj.unsqueeze(0))
        value = (-trajectory.sum(-1) + floored(cross).sum((-2, -1))).mean()
    updater.encoder_optimizer.zero_grad()
    with clock("InfoNCE backward"):
        value.backward()
    with clock("Adam (encoders)"):
        updater.encoder_optimizer.step()
    with clock("L_pred forward (g_φ, dynamics)"):
        prediction = loss.prediction_terms(batch)["loss_prediction"]
    for optimizer in updater.optimizers.values():
        optimizer.zero_grad()
    with clock("L_pred backward"):
        prediction.backward()
    with clock("Adam (encoders, dynamics)"):
        for optimizer in updater.optimizers.values():
            optimizer.step()


def profile_phases(
    env: str, encoder: str, negatives: str, rounds: int, warmup: int, seed: int, trajectories: int
) -> dict[str, float]:
    """Median ms of each phase of one step in Algorithm 1's order (``--profile``): the sampler's draw
    (of what ``negatives`` reads), g_φ's and h_w's forward passes on the InfoNCE batch, the InfoNCE
    math, its backward, Adam on the encoders, then L_pred's forward (g_φ again and the dynamics),
    backward and Adam on both."""
    model, sampler = build(env, encoder, seed, trajectories, negatives)
    sampler = paper_sampler(sampler.replay_buffer, seed, draw_negatives=negatives == "sampled")
    updater, clock = ContextModelUpdater(model, LR), PhaseClock()
    for i in range(warmup + rounds):
        clock.on = i >= warmup
        profiled_step(model, updater, sampler, clock)
    return clock.medians()


class PrefetchedBatches:
    """Exactly ``count`` results of ``sample()``, drawn in a background thread up to ``depth`` ahead:
    the next batch's gathers beside the current step (``--loop``'s prefetched contender).

    TorchRL's ``ReplayBuffer(prefetch=N)`` does this for a buffer's own ``sample()``; the
    ``ContextBatchSampler`` reads the storage itself, so it gets its own thread. One thread calls
    ``sample`` exactly ``count`` times in a row, so the batches, their order and the generator state
    afterwards are those of an unprefetched loop. Not used by the trainers: it made the loop slower
    (docs/performance.md, "The update step").

    Iterate once, with nothing else writing to the buffer or drawing from the sampler's generator until
    the iteration ends (an iteration's gradient steps: the buffer changes only between them). An
    exception in ``sample`` is raised by the iteration, at the batch it would have been. Leaving the loop
    early (``break``, an exception in the step) stops the thread; the generator has then advanced by
    the batches already drawn, up to ``depth`` more than were used.

    Args:
        sample: draws one batch (``ContextBatchSampler.sample``).
        count: how many batches.
        depth: how many batches may wait ready (1: the next step's).
    """

    def __init__(self, sample: Callable[[], TensorDictBase], count: int, depth: int = 1) -> None:
        if count < 0 or depth < 1:
            raise ValueError(f"count={count} must be >= 0 and depth={depth} >= 1")
        self.sample, self.count, self.depth = sample, count, depth

    def __iter__(self) -> Iterator[TensorDictBase]:
        if self.count == 0:
            return
        ready: queue.Queue = queue.Queue(maxsize=self.depth)
        stop = threading.Event()

        def draw() -> None:
            for _ in range(self.count):
                try:
                    item = (self.sample(), None)
                except Exception as error:  # handed to the consumer, raised there
                    item = (None, error)
                while not stop.is_set():
                    try:
                        ready.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set() or item[1] is not None:
                    return

        worker = threading.Thread(target=draw, name="PrefetchedBatches", daemon=True)
        worker.start()
        try:
            for _ in range(self.count):
                batch, error = ready.get()
                if error is not None:
                    raise error
                yield batch
        finally:
            stop.set()
            worker.join()


def loop_ms(
    env: str, encoder: str, negatives: str, steps: int, seed: int, trajectories: int, prefetch: bool
) -> float:
    """ms a step of ``steps`` consecutive steps, sampling included (``--loop``), as ``train_steps`` runs
    them: each batch drawn before its step, or drawn during the previous step (``PrefetchedBatches``)."""
    model, sampler = build(env, encoder, seed, trajectories, negatives)
    sampler = paper_sampler(sampler.replay_buffer, seed, draw_negatives=negatives == "sampled")
    updater = ContextModelUpdater(model, LR)
    for _ in range(3):  # warm-up
        updater.step(sampler.sample())
    batches = (
        PrefetchedBatches(sampler.sample, steps) if prefetch else (sampler.sample() for _ in range(steps))
    )
    start = time.perf_counter()
    for batch in batches:
        updater.step(batch)
    return (time.perf_counter() - start) / steps * 1e3
