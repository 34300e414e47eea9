"""ContextBatchSampler's batches are pinned bit for bit: for fixed buffers and generator seeds, every
key of ``sample()`` must hash to what tests/data/context_batch_sampler_golden.json recorded (the same
draws, in the same order). Regenerate only for an intended change of the sampling rules:
``python tests/test_context_batch_sampler_golden.py``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_domino import keys
from torchrl_domino.data import ContextBatchSampler

GOLDEN = Path(__file__).parent / "data" / "context_batch_sampler_golden.json"
# trajectory lengths and settings of the stored episodes (ids 0, 1, ...); setting 2 is alone
EPISODES = [(20, 0), (25, 0), (9, 1), (30, 1), (22, 2), (6, 0)]
CASES = {
    "default": {"capacity": 1000, "kwargs": {}},
    "full_histories": {"capacity": 1000, "kwargs": {"min_history": 4}},
    "long_segments": {"capacity": 1000, "kwargs": {"segment_len": 12}},
    "not_contrastive": {"capacity": 1000, "kwargs": {"contrastive": False}},
    "circular": {"capacity": 80, "kwargs": {}},
}


def _buffer(capacity: int) -> TensorDictReplayBuffer:
    gen = torch.Generator().manual_seed(1234)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity))
    for traj_id, (length, setting) in enumerate(EPISODES):
        obs = torch.randn(length + 1, 3, generator=gen)
        step = TensorDict(
            {
                keys.OBSERVATION: obs[:-1],
                ("next", keys.OBSERVATION): obs[1:],
                keys.ACTION: torch.randn(length, 2, generator=gen, dtype=torch.float64),
                keys.TRAJ_IDS: torch.full((length,), traj_id),
                keys.SETTING_ID: torch.full((length,), setting),
                keys.CONFOUNDERS: torch.randn(length, 2, generator=gen),
            },
            batch_size=[length],
        )
        buffer.extend(step)
    return buffer


def _fingerprints(case: str) -> dict[str, str]:
    spec = CASES[case]
    sampler = ContextBatchSampler(
        _buffer(spec["capacity"]),
        history_len=4,
        future_len=3,
        num_negatives=5,
        batch_size=16,
        drop_short_trajectories=True,
        generator=torch.Generator().manual_seed(7),
        **spec["kwargs"],
    )
    out = {}
    for draw in range(2):  # the second batch checks that the generator stream moves on alike
        batch = sampler.sample()
        for key, value in batch.items(True, True):
            name = f"{draw}/{'.'.join(key) if isinstance(key, tuple) else key}"
            digest = hashlib.sha256(value.contiguous().numpy().tobytes()).hexdigest()[:16]
            out[name] = f"{value.dtype} {list(value.shape)} {digest}"
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_batches_are_bit_identical_to_the_recorded_ones(case):
    recorded = json.loads(GOLDEN.read_text())[case]
    assert _fingerprints(case) == recorded


if __name__ == "__main__":
    GOLDEN.write_text(
        json.dumps({case: _fingerprints(case) for case in CASES}, indent=1, sort_keys=True) + "\n"
    )
