"""Stand-in networks and policies that checks hand to a student's code, to watch what it does.

Used by the public checks (:mod:`flappy.public_checks`) and by the grader's hidden ones.
"""

from __future__ import annotations

import torch
from torch import nn


class Probe(nn.Module):
    """A velocity network ``model(x (B, 20), state (B, 4), t (B,)) -> (B, 20)`` that records every call.

    It answers with ``field(x, t)`` (zero velocity by default).
    """

    def __init__(self, field=None):
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(()))  # so that an autograd graph would show
        self.field = field or (lambda x, t: torch.zeros_like(x))
        self.calls: list[dict] = []

    def forward(self, x, state, t):
        self.calls.append({"x": x.detach().clone(), "state": state,
                           "t": t.detach().clone() if hasattr(t, "detach") else t})
        return self.field(x, t) + self.weight * 0.0

    @property
    def taus(self) -> list[float]:
        """The flow time of each call (of its first row), rounded to 6 digits."""
        return [round(float(c["t"].reshape(-1)[0]), 6) for c in self.calls]


class Bundle(nn.Module):
    """A FlowMatchingPolicy-shaped object: ``.model`` and ``.schedule``."""

    def __init__(self, model, schedule):
        super().__init__()
        self.model = model
        self.schedule = schedule


def linear_layer_sizes(module) -> list[tuple[int, int]]:
    """``(in_features, out_features)`` of each ``nn.Linear`` in ``module``, in order.

    A module that lives in another process (the grader's stand-in for a student's
    object) is not an ``nn.Module`` here; it answers for itself.
    """
    if not isinstance(module, nn.Module) and callable(getattr(type(module), "linear_layer_sizes", None)):
        return type(module).linear_layer_sizes(module)
    return [(m.in_features, m.out_features) for m in module.modules() if isinstance(m, nn.Linear)]


def shape(x) -> str:
    """``x``'s shape as a tuple's text, or its type's name when it has no shape (for messages)."""
    return str(tuple(x.shape)) if hasattr(x, "shape") else type(x).__name__
