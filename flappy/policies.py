"""Policy wrappers that the notebooks and the CLI share.

``FlowMatchingPolicy`` bundles the velocity network (``.model``) with the student's
schedule (``.schedule``, anything with ``interpolate(x1, t)`` and
``sample(model, state)``) and acts by sampling: ``policy(state (B, 4)) -> (B, 20)``.
"""

from __future__ import annotations

import torch
from torch import nn

from flappy.physics import ACTION_CHUNK
from flappy.unet import TemporalNoisePredictor

# The network the reference trains: sized for speed on two CPU cores (see benchmarks/RESULTS.md).
DEFAULT_DOWN_DIMS = (16, 32, 64)
DEFAULT_BLOCKS_PER_STAGE = 1
# The expert's target heights: the middle of [0, 1], and their spread over the demonstrations of both
# courses (0.140 on hard; tests/test_model_and_training.py measures it). The network's preconditioning
# uses them; being a little off costs nothing but speed.
CHUNK_MEAN = 0.5
CHUNK_STD = 0.14


def make_velocity_net() -> TemporalNoisePredictor:
    """The course's velocity network, ``(x (B, 20), state (B, 4), t (B,)) -> (B, 20)``."""
    return TemporalNoisePredictor(ACTION_CHUNK, 4, DEFAULT_DOWN_DIMS, blocks_per_stage=DEFAULT_BLOCKS_PER_STAGE,
                                  chunk_mean=CHUNK_MEAN, chunk_std=CHUNK_STD)


class FlowMatchingPolicy(nn.Module):
    """``.model`` (velocity net) + ``.schedule``; ``forward(state (B, 4)) -> chunk (B, 20)``."""

    def __init__(self, schedule, model: nn.Module | None = None):
        super().__init__()
        for method in ("interpolate", "sample"):
            if not callable(getattr(schedule, method, None)):
                raise TypeError(f"the schedule needs a method {method}(); got {type(schedule).__name__}")
        self.model = model if model is not None else make_velocity_net()
        self.schedule = schedule

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.schedule.sample(self.model, state)
