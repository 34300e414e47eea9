"""A TorchRL replay buffer around a block of flat stored steps."""

from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer


def replay_buffer_of(data: TensorDictBase) -> TensorDictReplayBuffer:
    """A TorchRL replay buffer holding exactly the flat steps ``data`` ``[N]``."""
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(data.shape[0]))
    buffer.extend(data)
    return buffer
