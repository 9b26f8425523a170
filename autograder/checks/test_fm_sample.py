"""Grading of Task 2 of P2 (FlowMatchingSchedule.sample): its public checks (flappy.public_checks.fm_sample) and the hidden ones here."""

import pytest
import torch

from flappy.probes import Probe

# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.fm_sample import check_queries_at_i_over_n, check_shape_range_and_no_graph, sample_with  # noqa: F401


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


@pytest.mark.points(1)
def check_euler_steps_and_one_clamp_at_the_end(defs):
    state = torch.rand(4, 4)
    probe = Probe(lambda x, t: torch.full_like(x, 0.3))
    out = sample_with(defs, probe, state, num_steps=5)
    start = probe.calls[0]["x"]
    assert torch.allclose(out, (start + 0.3).clamp(0, 1), atol=1e-5), (
        "with a constant velocity of 0.3, Euler integration from tau = 0 to 1 should move the start by exactly 0.3")
    # Out of the box and back: +2 for the first five queries, -2 for the next five.
    counter = iter(range(1000))
    probe = Probe(lambda x, t: torch.full_like(x, 2.0 if next(counter) < 5 else -2.0))
    out = sample_with(defs, probe, state, num_steps=10)
    start = probe.calls[0]["x"]
    assert torch.allclose(out, start.clamp(0, 1), atol=1e-5), (
        "the result depends on values clamped mid-flow: clamp once, after the last Euler step, not inside the loop")
    # A linear field: Euler multiplies by (1 + k / n) at every step.
    probe = Probe(lambda x, t: -0.5 * x)
    out = sample_with(defs, probe, state, num_steps=8)
    start = probe.calls[0]["x"]
    expected = (start * (1 - 0.5 / 8) ** 8).clamp(0, 1)
    assert torch.allclose(out, expected, atol=1e-5), (
        "for the field v = -x / 2, sample does not match Euler's x <- x + (1/n) v(x, tau)")
