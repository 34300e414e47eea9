"""Training-batch samplers over TorchRL replay buffers."""

from torchrl_domino.data.context_batch_sampler import ContextBatchSampler

__all__ = ["ContextBatchSampler"]
