"""Task 3 of P2: flow_matching_loss draws tau ~ U(0, 1) per row and regresses the velocity."""

from __future__ import annotations

import torch

from flappy.probes import Bundle, Probe
from flappy.public_checks import points


class KnownSchedule:
    """interpolate returns a known pair, so the loss's arithmetic can be checked exactly."""

    def __init__(self):
        self.seen = []

    def interpolate(self, x1, t):
        self.seen.append(t.detach().clone())
        return x1 + 1.0, torch.full_like(x1, 2.0)

    def sample(self, model, state):  # pragma: no cover - not used by the loss
        raise AssertionError("flow_matching_loss should not sample")


def loss_with(defs, probe, schedule, batch=64):
    """The student's loss on a policy made of ``probe`` and ``schedule``, for a seeded batch of ``batch`` rows."""
    torch.manual_seed(0)
    return defs.flow_matching_loss(Bundle(probe, schedule), torch.rand(batch, 4), torch.rand(batch, 20))


@points(1)
def check_scalar_that_backpropagates(defs):
    # A known schedule, not the student's: a bug of interpolate must not cost the loss its points.
    probe = Probe(lambda x, t: torch.zeros_like(x))
    loss = loss_with(defs, probe, KnownSchedule())
    assert isinstance(loss, torch.Tensor) and loss.ndim == 0, "flow_matching_loss must return a scalar tensor"
    loss.backward()
    assert probe.weight.grad is not None, "the loss does not backpropagate into policy.model"


@points(1)
def check_one_uniform_time_per_row(defs):
    probe, schedule = Probe(), KnownSchedule()
    loss_with(defs, probe, schedule, batch=4096)
    assert schedule.seen, "flow_matching_loss did not call policy.schedule.interpolate"
    t = schedule.seen[0].reshape(-1)
    assert t.numel() == 4096, f"interpolate got {t.numel()} times for a batch of 4096: draw one tau per row"
    assert t.min() >= 0 and t.max() <= 1, "tau fell outside [0, 1]: torch.rand draws U(0, 1), torch.randn does not"
    assert t.std() > 0.2, "tau hardly varies across the batch: draw a fresh tau for every row"
    assert abs(t.mean() - 0.5) < 0.03 and abs(t.std() - 0.2887) < 0.02, (
        f"tau should be uniform on [0, 1]; it has mean {t.mean():.2f} and std {t.std():.2f}")
    assert torch.equal(probe.calls[0]["t"].reshape(-1), t), "the model should be asked at the same tau that interpolate used"


CHECKS = [check_scalar_that_backpropagates, check_one_uniform_time_per_row]

# The notebook definitions these checks use, in the order their cells come.
NEEDS = ("flow_matching_loss",)
