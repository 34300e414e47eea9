"""Model-predictive planners: the batched CEM planner with adaptive head selection."""

from torchrl_domino.planners.cem import CEMPlanner

__all__ = ["CEMPlanner"]
