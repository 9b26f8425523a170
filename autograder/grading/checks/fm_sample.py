"""Grading of Task 2 of P2 (FlowMatchingSchedule.sample).

Its public checks come from flappy.public_checks.fm_sample; the hidden ones are here.
"""

import pytest
import torch

from flappy.probes import Probe

# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.fm_sample import (  # noqa: F401
    check_queries_at_i_over_n,
    check_shape_range_and_no_graph,
    sample_with,
    step_count_message,
)


@pytest.mark.points(1)
def check_starts_from_standard_normal_noise(defs):
    probe = Probe()
    torch.manual_seed(0)
    sample_with(defs, probe, torch.rand(2000, 4), num_steps=2)
    start = probe.calls[0]["x"]
    mean, std = start.mean().item(), start.std().item()
    assert abs(mean) < 0.05 and abs(std - 1) < 0.05, (
        f"sample started from numbers with mean {mean:.2f} and std {std:.2f}; it must start from N(0, I)"
        + (" (torch.rand is uniform; use torch.randn)" if abs(mean - 0.5) < 0.05 else ""))
    probe = Probe()
    sample_with(defs, probe, torch.empty(3, 4, device="meta"), num_steps=2)
    assert probe.calls[0]["x"].device.type == "meta", (
        "sample created its noise on another device than the state: pass device=state.device")


def _euler(start, velocity, n, clamp_every_step=False, clamp_at_the_end=True):
    """Euler's ``x <- x + (1/n) velocity(i, x)`` from ``start`` (B, 20), clamped to [0, 1] as asked."""
    x = start
    for i in range(n):
        x = x + velocity(i, x) / n
        if clamp_every_step:
            x = x.clamp(0, 1)
    return x.clamp(0, 1) if clamp_at_the_end else x


EULER_CASES = [
    # (num_steps, velocity(i, x), what a wrong result means)
    (5, lambda i, x: torch.full_like(x, 0.3),
     "with a constant velocity of 0.3, Euler integration from tau = 0 to 1 should move the start by exactly 0.3"),
    (10, lambda i, x: torch.full_like(x, 2.0 if i < 5 else -2.0),
     "with a velocity of +2 for the first five of ten steps and -2 for the last five, sample should end where it "
     "started (clamped to [0, 1])"),
    (8, lambda i, x: -0.5 * x, "for the field v = -x / 2, sample does not match Euler's x <- x + (1/n) v(x, tau)"),
]


@pytest.mark.points(1)
def check_euler_steps_and_one_clamp_at_the_end(defs):
    state = torch.rand(4, 4)
    for n, velocity, meaning in EULER_CASES:
        calls = iter(range(10_000))
        probe = Probe(lambda x, t: velocity(next(calls), x))
        out = sample_with(defs, probe, state, num_steps=n)
        mistake = step_count_message(n, len(probe.calls))
        if mistake:
            raise AssertionError(mistake)
        start = probe.calls[0]["x"]
        if torch.allclose(out, _euler(start, velocity, n), atol=1e-5):
            continue
        if torch.allclose(out, _euler(start, velocity, n, clamp_at_the_end=False), atol=1e-5):
            raise AssertionError("sample returns the Euler result without clamping it: clamp it to [0, 1] once, "
                                 "after the last step")
        if torch.allclose(out, _euler(start, velocity, n, clamp_every_step=True), atol=1e-5):
            raise AssertionError("sample clamps inside the loop, so the flow is cut off mid-way: clamp once, "
                                 "after the last Euler step")
        raise AssertionError(meaning)
