"""Task 2 of P2: FlowMatchingSchedule.sample integrates the model from N(0, I) with Euler steps."""

from __future__ import annotations

import torch

from flappy.probes import Probe, shape
from flappy.public_checks import points


def sample_with(defs, model, state, num_steps=20):
    """The student's ``sample(model, state (B, 4))`` with ``num_steps`` Euler steps: ``(B, 20)``."""
    return defs.FlowMatchingSchedule(num_steps=num_steps).sample(model, state)


@points(1)
def check_shape_range_and_no_graph(defs):
    probe = Probe(lambda x, t: torch.full_like(x, 3.0))
    out = sample_with(defs, probe, torch.rand(5, 4), num_steps=4)
    assert isinstance(out, torch.Tensor) and out.shape == (5, 20), (
        f"for states of shape (5, 4) sample returned {shape(out)}; expected (5, 20)")
    assert out.min() >= 0 and out.max() <= 1, (
        f"sample returned values in [{out.min():.2f}, {out.max():.2f}]: clamp the result to [0, 1] at the end")
    assert not out.requires_grad, "sample built an autograd graph: it should run under torch.no_grad()"


def step_count_message(n: int, calls: int) -> str | None:
    """What is wrong when ``sample`` with ``num_steps = n`` called the model ``calls`` times, or None."""
    if calls == n:
        return None
    if calls == n + 1:
        return (f"with num_steps = {n}, sample called the model {calls} times, one too many: take exactly num_steps "
                "Euler steps (for i in range(self.num_steps)); a `while tau < 1` loop that adds dt can overshoot, "
                "because the rounded steps can add up to just under 1")
    return f"with num_steps = {n}, sample called the model {calls} times; it should be {n}, once per Euler step"


@points(1)
def check_queries_at_i_over_n(defs):
    for n in (1, 4, 10, 20):
        probe = Probe()
        sample_with(defs, probe, torch.rand(3, 4), num_steps=n)
        expected = [round(i / n, 6) for i in range(n)]
        wrong_count = step_count_message(n, len(probe.calls))
        assert wrong_count is None, wrong_count
        if probe.taus != expected:
            first_wrong = next(i for i, (a, b) in enumerate(zip(probe.taus, expected)) if a != b)
            raise AssertionError(
                f"with num_steps = {n}, query {first_wrong} was at tau = {probe.taus[first_wrong]:g}; "
                f"it should be at tau = {expected[first_wrong]:g} (the first query is at tau = 0)")
        for call in probe.calls:
            assert call["t"].shape == (3,), (
                f"the model got t of shape {shape(call['t'])}; it expects one time per row, (3,)")


CHECKS = [check_shape_range_and_no_graph, check_queries_at_i_over_n]

# The notebook definitions these checks use, in the order their cells come.
NEEDS = ("FlowMatchingSchedule",)
