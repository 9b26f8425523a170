"""Task 1 of P2: FlowMatchingSchedule.interpolate(x1, t) -> (x_t, velocity) on the line from noise to data."""

from __future__ import annotations

import torch

from flappy.probes import shape
from flappy.public_checks import points


def interpolate_pair(defs, x1, t, schedule=None):
    """``schedule.interpolate(x1 (B, 20), t (B,))``, checked to be a pair ``(x_t, velocity)``."""
    try:
        out = (schedule or defs.FlowMatchingSchedule()).interpolate(x1, t)
    except RuntimeError as error:
        if "must match the size" not in str(error):
            raise
        raise AssertionError(f"interpolate raised RuntimeError: {error}. t has shape (B,), one time per row: give it "
                             "a trailing axis (t.reshape(-1, 1)) before multiplying a (B, 20) tensor") from None
    assert isinstance(out, (tuple, list)) and len(out) == 2, (
        f"interpolate returned {type(out).__name__}; it must return a pair (x_t, velocity)")
    return out


@points(1)
def check_shapes_dtype_and_device(defs):
    for dtype in (torch.float32, torch.float64):
        x_t, v = interpolate_pair(defs, torch.rand(6, 20, dtype=dtype), torch.rand(6, dtype=dtype))
        for name, value in (("x_t", x_t), ("velocity", v)):
            assert isinstance(value, torch.Tensor) and value.shape == (6, 20), (
                f"for x1 of shape (6, 20), {name} has shape {shape(value)}; expected (6, 20)")
            assert value.dtype == dtype, (
                f"for x1 of dtype {dtype}, {name} came back as {value.dtype}: make the noise like x1")
    x_t, v = interpolate_pair(defs, torch.empty(3, 20, device="meta"), torch.empty(3, device="meta"))
    assert x_t.device.type == "meta" and v.device.type == "meta", (
        "interpolate made a tensor on another device than x1: create the noise on x1's device (torch.randn_like(x1))")


@points(1)
def check_velocity_and_one_time_per_row(defs):
    torch.manual_seed(1)
    x1, t = torch.rand(32, 20), torch.rand(32)
    x_t, v = interpolate_pair(defs, x1, t)
    landed = x_t + (1 - t[:, None]) * v
    if torch.allclose(x_t - (1 - t[:, None]) * v, x1, atol=1e-4):
        raise AssertionError("the velocity points from the data to the noise; it should be x1 - noise")
    assert torch.allclose(landed, x1, atol=1e-4), (
        "x_t + (1 - tau) * velocity should land exactly on x1, row by row; it does not "
        "(is tau broadcast per row, t.view(-1, 1), and is the velocity x1 - noise?)")


CHECKS = [check_shapes_dtype_and_device, check_velocity_and_one_time_per_row]

# The notebook definitions these checks use, in the order their cells come.
NEEDS = ("FlowMatchingSchedule",)
