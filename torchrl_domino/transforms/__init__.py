"""Environment transforms: confounder sampling and history stacking."""

from torchrl_domino.transforms.confounder_sampler import ConfounderSampler, switch_split

__all__ = ["ConfounderSampler", "switch_split"]
