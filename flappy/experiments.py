"""Small experiments the notebooks run on a student's own code.

``starting_from_zeros()`` answers "what does the choosing?" in Problem 2: inside it,
``torch.randn`` and ``torch.randn_like`` return zeros, so a ``sample`` that draws its
starting noise with either of them starts every chunk from the same point. With 20
Euler steps the learned field still carries that point to one gap or the other: the
integration does the getting there. With one step every start lands near the mean.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch


@contextmanager
def starting_from_zeros():
    """Within the block, ``torch.randn(*shape)`` and ``torch.randn_like(x)`` give zeros of the same shape."""
    real_randn, real_randn_like = torch.randn, torch.randn_like

    def zeros(*size, **kwargs):
        kwargs.pop("generator", None)
        return torch.zeros(*size, **kwargs)

    def zeros_like(x, **kwargs):
        kwargs.pop("generator", None)
        return torch.zeros_like(x, **kwargs)

    torch.randn, torch.randn_like = zeros, zeros_like
    try:
        yield
    finally:
        torch.randn, torch.randn_like = real_randn, real_randn_like
