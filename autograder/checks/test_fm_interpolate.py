"""Task 1 of P2: FlowMatchingSchedule.interpolate(x1, t) -> (x_t, velocity) on the line from noise to data."""

import pytest
import torch

from autograder.probes import shape


def _pair(defs, x1, t, schedule=None):
    out = (schedule or defs.FlowMatchingSchedule()).interpolate(x1, t)
    assert isinstance(out, (tuple, list)) and len(out) == 2, (
        f"interpolate returned {type(out).__name__}; it must return a pair (x_t, velocity)")
    return out


@pytest.mark.points(1)
def check_shapes_dtype_and_device(defs):
    for dtype in (torch.float32, torch.float64):
        x_t, v = _pair(defs, torch.rand(6, 20, dtype=dtype), torch.rand(6, dtype=dtype))
        for name, value in (("x_t", x_t), ("velocity", v)):
            assert isinstance(value, torch.Tensor) and value.shape == (6, 20), (
                f"for x1 of shape (6, 20), {name} has shape {shape(value)}; expected (6, 20)")
            assert value.dtype == dtype, f"for x1 of dtype {dtype}, {name} came back as {value.dtype}: make the noise like x1"
    x_t, v = _pair(defs, torch.empty(3, 20, device="meta"), torch.empty(3, device="meta"))
    assert x_t.device.type == "meta" and v.device.type == "meta", (
        "interpolate made a tensor on another device than x1: create the noise on x1's device (torch.randn_like(x1))")


@pytest.mark.points(1)
def check_endpoints_and_noise(defs):
    torch.manual_seed(0)
    x1 = torch.rand(8, 20)
    x_t, _ = _pair(defs, x1, torch.ones(8))
    assert torch.allclose(x_t, x1, atol=1e-6), "at tau = 1, x_t should be the data x1 (it is not: are noise and data swapped?)"
    schedule = defs.FlowMatchingSchedule()
    noise, _ = _pair(defs, torch.full((4000, 20), 5.0), torch.zeros(4000), schedule)
    rows = noise[:50]
    assert (rows[1:] - rows[:1]).abs().max() > 0.1, "every row got the same noise: draw noise of x1's full shape"
    mean, std = noise.mean().item(), noise.std().item()
    assert abs(mean) < 0.05 and abs(std - 1) < 0.05, (
        f"at tau = 0, x_t should be standard normal noise; it has mean {mean:.2f} and std {std:.2f}"
        + (" (torch.rand draws uniform numbers; the noise needs torch.randn)" if abs(mean - 0.5) < 0.05 else ""))
    again, _ = _pair(defs, torch.full((4000, 20), 5.0), torch.zeros(4000), schedule)
    assert not torch.allclose(noise, again), "two calls gave the same noise: draw fresh noise on every call"


@pytest.mark.points(1)
def check_velocity_and_one_time_per_row(defs):
    torch.manual_seed(1)
    x1, t = torch.rand(32, 20), torch.rand(32)
    x_t, v = _pair(defs, x1, t)
    landed = x_t + (1 - t[:, None]) * v
    if torch.allclose(x_t - (1 - t[:, None]) * v, x1, atol=1e-4):
        raise AssertionError("the velocity points from the data to the noise; it should be x1 - noise")
    assert torch.allclose(landed, x1, atol=1e-4), (
        "x_t + (1 - tau) * velocity should land exactly on x1, row by row; it does not "
        "(is tau broadcast per row, t.view(-1, 1), and is the velocity x1 - noise?)")
