"""Can a cross estimator decompose the context at all? Two independent gains, two heads, no env.

The system: a 2-D state, ``s' = s + g ⊙ a`` with a gain pair ``g`` drawn per setting; a row trains two
heads (:func:`train_two_heads`) under one cross estimator and positive rule and scores how much each head
knows of each gain (:func:`gap`). ``benchmarks/two_gains.py`` runs the rows and prints the table.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import torch
from tensordict import TensorDict
from torch import Tensor, nn

from torchrl_domino import keys
from torchrl_domino.analysis.probing import per_head_r2
from torchrl_domino.modules import ContextEncoder, TrajectoryEncoder
from torchrl_domino.objectives import DecomposedInfoNCELoss

HISTORY_LEN, SETTINGS, BATCH = 10, 256, 128


CONTEXT_DIM = 10  # m, as recipes/encoder/set.yaml


SPLIT = "split"  # not an estimator: the encoder built split by gain, the value Eq. 6 gives the split


# estimator:negatives:K−1 (in_batch ignores K); cross weights 1 (cca: nats-like scale) and 3 (in [0, 1])
DEFAULT_ROWS = (
    "none:sampled:1",
    "floor:sampled:1",
    "cca:sampled:1",
    "nhsic:sampled:1:3",
    "dcor:sampled:1:3",
    "cca:sampled:15",
    "nhsic:sampled:15:3",
    "cca:in_batch:0",
    "nhsic:in_batch:0:10",
    "split:sampled:1",
    "split:sampled:15",
    "split:in_batch:0",
)


GRID = 16  # values per gain on the grid of the setting_grid and shared_factor rows: 256 settings


POSITIVE_ROWS = ("setting", "setting_grid", "shared_factor")


class Row(NamedTuple):
    estimator: str
    negatives: str
    num_negatives: int
    cross_weight: float = 1.0
    positives: str = "setting"

    @classmethod
    def parse(cls, text: str) -> Row:
        parts = text.split(":")
        if len(parts) not in (3, 4, 5):
            raise SystemExit(
                f"error: row {text!r} must be estimator:negatives:K-1[:cross_weight[:positives]]"
            )
        weight = float(parts[3]) if len(parts) >= 4 else 1.0
        positives = parts[4] if len(parts) == 5 else "setting"
        if positives not in POSITIVE_ROWS:
            raise SystemExit(f"error: row {text!r}: positives {positives!r} is not one of {POSITIVE_ROWS}")
        return cls(parts[0], parts[1], int(parts[2]), weight, positives)

    @property
    def grid(self) -> bool:
        return self.positives != "setting"

    def __str__(self) -> str:
        k = "in-batch" if self.negatives == "in_batch" else f"K={self.num_negatives + 1}"
        positives = "" if self.positives == "setting" else f", {self.positives}"
        return f"{self.estimator} (w={self.cross_weight:g}), {k}{positives}"


def gain_histories(gains: Tensor, generator: torch.Generator) -> Tensor:
    """Histories ``[n, H, 6]`` of slots ``(s, a, s' − s)``, one gain pair ``gains`` ``[n, 2]`` each."""
    shape = (gains.shape[0], HISTORY_LEN, 2)
    state = torch.randn(shape, generator=generator)
    action = 0.5 + 0.5 * torch.rand(shape, generator=generator)
    delta = gains.unsqueeze(1) * action + 0.01 * torch.randn(shape, generator=generator)
    return torch.cat([state, action, delta], -1)


def draw_gains(size: int, generator: torch.Generator) -> Tensor:
    return 0.5 + 1.5 * torch.rand(size, 2, generator=generator)


def grid_gains() -> Tensor:
    """``[GRID², 2]``: every pair of ``GRID`` gain values in [0.5, 2], setting ``i · GRID + j``."""
    values = torch.linspace(0.5, 2.0, GRID)
    return torch.cartesian_prod(values, values)


def factor_batch(
    pool: Tensor, generator: torch.Generator, num_negatives: int, size: int = BATCH
) -> TensorDict:
    """:func:`gain_batch` on the grid with ``shared_factor``'s draws: head i's positive shares gain i's
    grid value with the anchor and differs in the other; its ``num_negatives`` negatives differ in gain
    i (the in-batch form reads the ``confounders`` instead)."""
    td = gain_batch(pool, generator, 0, size)
    setting = td[keys.SETTING_ID]
    index = torch.stack([setting // GRID, setting % GRID], -1)  # [B, 2] grid coordinates

    def other_than(own: Tensor) -> Tensor:  # uniform grid coordinates other than ``own``
        return (own + torch.randint(1, GRID, own.shape, generator=generator)) % GRID

    def settings_of(first: Tensor, second: Tensor) -> Tensor:
        return first * GRID + second

    positive = torch.stack(  # head 0 keeps gain 1's value, head 1 gain 2's
        [
            settings_of(index[:, 0], other_than(index[:, 1])),
            settings_of(other_than(index[:, 0]), index[:, 1]),
        ],
        -1,
    )  # [B, 2]
    td[keys.POSITIVE] = factor_part(pool, positive, generator)
    td[keys.CONFOUNDERS] = pool[setting]
    if num_negatives:
        shape = (size, 2, num_negatives)
        anchor = index.unsqueeze(-1).expand(size, 2, num_negatives)
        free = torch.randint(0, GRID, shape, generator=generator)
        negative = torch.stack(
            [
                settings_of(other_than(anchor[:, 0]), free[:, 0]),
                settings_of(free[:, 1], other_than(anchor[:, 1])),
            ],
            1,
        )  # [B, 2, K-1]
        td[keys.NEGATIVES] = factor_part(pool, negative, generator)
        shift = torch.randint(1, pool.shape[0], (size, num_negatives), generator=generator)
        td[keys.OTHER_EPISODES] = factor_part(pool, (setting.unsqueeze(1) + shift) % pool.shape[0], generator)
    return td


def factor_part(pool: Tensor, ids: Tensor, generator: torch.Generator) -> TensorDict:
    """Histories of settings ``ids`` (any shape), with their setting ids and gains (``confounders``)."""
    shape = ids.shape
    histories = gain_histories(pool[ids].reshape(-1, 2), generator).reshape(*shape, HISTORY_LEN, 6)
    mask = torch.ones(*shape, HISTORY_LEN, dtype=torch.bool)
    return TensorDict(
        {keys.HISTORY: histories, keys.HISTORY_MASK: mask, keys.SETTING_ID: ids, keys.CONFOUNDERS: pool[ids]},
        shape,
    )


def gain_batch(pool: Tensor, generator: torch.Generator, num_negatives: int, size: int = BATCH) -> TensorDict:
    """Anchors, same-setting positives and same-episode histories from ``pool`` ``[S, 2]``, with the
    ``setting_id`` and ``traj_ids`` the in-batch form masks by (every anchor its own episode), and
    ``num_negatives`` segments and other-episode histories of other settings per anchor (sampled form).
    """
    setting = torch.randint(0, pool.shape[0], (size,), generator=generator)

    def part(gains: Tensor, ids: Tensor) -> TensorDict:
        shape = ids.shape
        histories = gain_histories(gains.reshape(-1, 2), generator).reshape(*shape, HISTORY_LEN, 6)
        mask = torch.ones(*shape, HISTORY_LEN, dtype=torch.bool)
        return TensorDict({keys.HISTORY: histories, keys.HISTORY_MASK: mask, keys.SETTING_ID: ids}, shape)

    td = part(pool[setting], setting).set(keys.TRAJ_IDS, torch.arange(size))
    td[keys.POSITIVE] = part(pool[setting], setting)
    td[keys.SAME_EPISODE] = part(pool[setting], setting)
    if num_negatives:
        shift = torch.randint(1, pool.shape[0], (size, num_negatives), generator=generator)
        other = (setting.unsqueeze(1) + shift) % pool.shape[0]  # never the anchor's own setting
        td[keys.NEGATIVES] = part(pool[other], other)
        td[keys.OTHER_EPISODES] = part(pool[other], other)
    return td


class Trained(NamedTuple):
    per_head: Tensor  # [2 heads, 2 gains], held-out ridge R²
    trajectory: list[float]  # each head's I(c_i; T), nats, mean of the last 10 % of steps
    cross: float  # the cross statistic of the pair, same window
    log_k: float
    seconds: float


class SplitByGain(nn.Module):
    """The decomposition built in: head i is an encoder of gain i's coordinates ``(s_i, a_i, Δs_i)``
    alone, so each head can carry only its gain. Its I(c_i; T) terms are what Eq. 6 gives the split."""

    def __init__(self, context_dim: int = CONTEXT_DIM) -> None:
        super().__init__()
        self.heads = nn.ModuleList(
            ContextEncoder(1, 1, history_len=HISTORY_LEN, num_contexts=1, context_dim=context_dim).module
            for _ in range(2)
        )

    def forward(self, history: Tensor, mask: Tensor, slots: Tensor | None = None) -> Tensor:
        columns = ([0, 2, 4], [1, 3, 5])  # slot layout (s, a, s' − s), 2-D each
        return torch.cat(
            [head(history[..., c], mask) for head, c in zip(self.heads, columns, strict=True)], -2
        )


def train_two_heads(row: Row, steps: int = 1500, seed: int = 0, context_dim: int = CONTEXT_DIM) -> Trained:
    """A two-head encoder (``context_dim`` per head, the recipes' m) trained on the two-gain system
    with ``row``'s loss; its head × gain matrix. ``row.estimator == "split"``: the
    :class:`SplitByGain` encoder, no cross term."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    pool = grid_gains() if row.grid else draw_gains(SETTINGS, generator)
    factored = row.positives == "shared_factor"
    encoder = ContextEncoder(2, 2, history_len=HISTORY_LEN, num_contexts=2, context_dim=context_dim)
    split = row.estimator == SPLIT
    if split:
        encoder.module = SplitByGain(context_dim)
    trajectory_encoder = TrajectoryEncoder(2, 2, HISTORY_LEN, context_dim)
    loss = DecomposedInfoNCELoss(
        encoder,
        trajectory_encoder,
        cross_estimator="none" if split else row.estimator,
        negatives=row.negatives,
        cross_weight=row.cross_weight,
        positives="shared_factor" if factored else "setting",
    )
    optimizer = torch.optim.Adam(loss.parameters(), lr=1e-3)
    batch = factor_batch if factored else gain_batch
    num_negatives = row.num_negatives if loss.reads_sampled_negatives else 0
    tail = max(steps // 10, 1)
    trajectory, cross, log_k = torch.zeros(2), 0.0, 0.0
    start = time.perf_counter()
    for step in range(steps):
        out = loss(batch(pool, generator, num_negatives))
        optimizer.zero_grad()
        out["loss_infonce"].backward()
        optimizer.step()
        if step >= steps - tail:
            trajectory += out["infonce_trajectory"].detach() / tail
            cross += float(out["infonce_cross"][0, 1]) / tail
            log_k += float(out["log_k"]) / tail
    seconds = time.perf_counter() - start

    def probe_set(size: int, probe_seed: int) -> tuple[Tensor, Tensor]:
        g = torch.Generator().manual_seed(1000 + probe_seed)
        gains = draw_gains(size, g)
        mask = torch.ones(size, HISTORY_LEN, dtype=torch.bool)
        with torch.no_grad():
            return encoder.module(gain_histories(gains, g), mask), gains

    matrix = per_head_r2(*probe_set(2000, 1), *probe_set(1000, 2))
    return Trained(matrix, trajectory.tolist(), cross, log_k, seconds)


def gap(matrix: Tensor) -> float:
    """The smaller, over the gains, of (best head's R² − the other head's); a negative number when one
    head is best at both."""
    best = matrix.argmax(0)
    if best[0] == best[1]:
        return -float((matrix[best[0]] - matrix[1 - best[0]]).min())
    return float(min(matrix[best[g], g] - matrix[1 - best[g], g] for g in range(2)))
