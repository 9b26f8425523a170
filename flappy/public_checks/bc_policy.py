"""Task 1 of P1: BCPolicy maps (B, 4) states to (B, 20) chunks in (0, 1) through three linear layers."""

from __future__ import annotations

import torch

from flappy.probes import linear_layer_sizes, shape
from flappy.public_checks import points


@points(1)
def check_shapes(defs):
    policy = defs.BCPolicy()
    for batch in (1, 7):
        out = policy(torch.rand(batch, 4))
        assert isinstance(out, torch.Tensor), f"BCPolicy.forward returned {type(out).__name__}, not a tensor"
        assert out.shape == (batch, 20), f"for states of shape ({batch}, 4) BCPolicy returned {shape(out)}; expected ({batch}, 20)"
        assert out.dtype == torch.float32, f"BCPolicy returned dtype {out.dtype}; expected torch.float32"


@points(1)
def check_outputs_are_target_heights(defs):
    torch.manual_seed(0)
    out = defs.BCPolicy()(torch.randn(64, 4) * 50)
    assert out.min() >= 0 and out.max() <= 1, (
        f"for large inputs BCPolicy returned values in [{out.min():.2f}, {out.max():.2f}]; target heights must lie "
        "in (0, 1): end the network with a Sigmoid")


@points(1)
def check_three_linear_layers(defs):
    sizes = linear_layer_sizes(defs.BCPolicy())
    assert len(sizes) == 3, f"BCPolicy has {len(sizes)} nn.Linear layers; the task asks for exactly 3"
    assert sizes[0][0] == 4 and sizes[-1][1] == 20 and sizes[0][1] == sizes[1][0] and sizes[1][1] == sizes[2][0], (
        f"the layers map {sizes}; expected 4 -> hidden -> hidden -> 20")
    assert sizes[0][1] == 256, f"with the default hidden_dim the hidden width should be 256, got {sizes[0][1]}"


CHECKS = [check_shapes, check_outputs_are_target_heights, check_three_linear_layers]

# The notebook definitions these checks use, in the order their cells come.
NEEDS = ("BCPolicy",)
