"""Training-batch samplers over TorchRL replay buffers."""

from torchrl_domino.data.context_batch_sampler import ContextBatchSampler, positive_other_episode
from torchrl_domino.data.replay import replay_buffer_of

__all__ = ["ContextBatchSampler", "positive_other_episode", "replay_buffer_of"]
