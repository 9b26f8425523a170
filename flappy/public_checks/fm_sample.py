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


@points(1)
def check_queries_at_i_over_n(defs):
    for n in (1, 4, 20):
        probe = Probe()
        sample_with(defs, probe, torch.rand(3, 4), num_steps=n)
        expected = [round(i / n, 6) for i in range(n)]
        assert len(probe.calls) == n, f"with num_steps = {n}, sample called the model {len(probe.calls)} times; expected {n}"
        if probe.taus != expected:
            first_wrong = next(i for i, (a, b) in enumerate(zip(probe.taus, expected)) if a != b)
            raise AssertionError(
                f"with num_steps = {n}, query {first_wrong} was at tau = {probe.taus[first_wrong]:g}; "
                f"it should be at tau = {expected[first_wrong]:g} (the first query is at tau = 0)")
        for call in probe.calls:
            assert call["t"].shape == (3,), f"the model got t of shape {shape(call['t'])}; it expects one time per row, (3,)"


CHECKS = [check_shape_range_and_no_graph, check_queries_at_i_over_n]
