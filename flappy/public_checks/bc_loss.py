"""Task 2 of P1: bc_loss is the mean squared error of the policy's chunks, as a scalar tensor."""

from __future__ import annotations

import torch
from torch import nn

from flappy.public_checks import points


class Fixed(nn.Module):
    """A policy that answers every state with the same chunk `out` (1, 20), a parameter."""

    def __init__(self, out):
        super().__init__()
        self.out = nn.Parameter(out)

    def forward(self, states):
        return self.out.expand(len(states), -1)


@points(1)
def check_scalar_that_backpropagates(defs):
    policy = Fixed(torch.full((1, 20), 0.5))
    loss = defs.bc_loss(policy, torch.rand(8, 4), torch.rand(8, 20))
    assert isinstance(loss, torch.Tensor) and loss.ndim == 0, (
        f"bc_loss returned {tuple(loss.shape) if isinstance(loss, torch.Tensor) else type(loss).__name__}; "
        "it must return a scalar tensor")
    loss.backward()
    assert policy.out.grad is not None and policy.out.grad.abs().sum() > 0, "the loss does not backpropagate into the policy"


@points(1)
def check_mean_squared_error(defs):
    torch.manual_seed(0)
    prediction = torch.rand(1, 20)
    states, actions = torch.rand(16, 4), torch.rand(16, 20)
    expected = ((prediction - actions) ** 2).mean()
    got = defs.bc_loss(Fixed(prediction.clone()), states, actions).detach()
    if torch.isclose(got, expected * 16 * 20, rtol=1e-4):
        raise AssertionError("bc_loss sums the squared errors; take their mean (over the batch and the chunk)")
    assert torch.isclose(got, expected, rtol=1e-4), f"bc_loss gave {got:.5f}; the mean squared error is {expected:.5f}"


CHECKS = [check_scalar_that_backpropagates, check_mean_squared_error]

# The notebook definitions these checks use, in the order their cells come.
NEEDS = ("bc_loss",)
