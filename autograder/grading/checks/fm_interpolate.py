"""Grading of Task 1 of P2 (FlowMatchingSchedule.interpolate).

Its public checks come from flappy.public_checks.fm_interpolate; the hidden ones are here.
"""

import pytest
import torch

# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.fm_interpolate import (  # noqa: F401
    check_shapes_dtype_and_device,
    check_velocity_and_one_time_per_row,
    interpolate_pair,
)


@pytest.mark.points(1)
def check_endpoints_and_noise(defs):
    torch.manual_seed(0)
    x1 = torch.rand(8, 20)
    x_t, _ = interpolate_pair(defs, x1, torch.ones(8))
    assert torch.allclose(x_t, x1, atol=1e-6), "at tau = 1, x_t should be the data x1 (it is not: are noise and data swapped?)"
    schedule = defs.FlowMatchingSchedule()
    noise, _ = interpolate_pair(defs, torch.full((4000, 20), 5.0), torch.zeros(4000), schedule)
    rows = noise[:50]
    assert (rows[1:] - rows[:1]).abs().max() > 0.1, "every row got the same noise: draw noise of x1's full shape"
    mean, std = noise.mean().item(), noise.std().item()
    assert abs(mean) < 0.05 and abs(std - 1) < 0.05, (
        f"at tau = 0, x_t should be standard normal noise; it has mean {mean:.2f} and std {std:.2f}"
        + (" (torch.rand draws uniform numbers; the noise needs torch.randn)" if abs(mean - 0.5) < 0.05 else ""))
    again, _ = interpolate_pair(defs, torch.full((4000, 20), 5.0), torch.zeros(4000), schedule)
    assert not torch.allclose(noise, again), "two calls gave the same noise: draw fresh noise on every call"
