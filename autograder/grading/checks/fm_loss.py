"""Grading of Task 3 of P2 (flow_matching_loss).

Its public checks come from flappy.public_checks.fm_loss; the hidden ones are here.
"""

import pytest
import torch

from flappy.probes import Probe

# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.fm_loss import (  # noqa: F401
    KnownSchedule,
    check_one_uniform_time_per_row,
    check_scalar_that_backpropagates,
    loss_with,
)


@pytest.mark.points(1)
def check_mean_squared_error_on_the_velocity(defs):
    probe = Probe(lambda x, t: x * 0.0 + 0.5)
    loss = loss_with(defs, probe, KnownSchedule()).item()
    assert probe.calls, "flow_matching_loss did not call policy.model"
    fed = probe.calls[0]["x"]
    assert torch.all(fed >= 1.0), "the model should be given x_t from interpolate, not the clean actions"
    if abs(loss - 2.25 * 64 * 20) < 1e-2:
        raise AssertionError("the loss sums the squared errors; take their mean")
    assert abs(loss - 2.25) < 1e-4, (
        f"with a predicted velocity of 0.5 and a target velocity of 2, the loss should be (2 - 0.5)^2 = 2.25; "
        f"got {loss:.4f} (is the target the velocity returned by interpolate?)")
