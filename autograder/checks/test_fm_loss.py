"""Task 3 of P2: flow_matching_loss draws tau ~ U(0, 1) per row and regresses the velocity."""

import pytest
import torch

from autograder.probes import Bundle, Probe


class KnownSchedule:
    """interpolate returns a known pair, so the loss's arithmetic can be checked exactly."""

    def __init__(self):
        self.seen = []

    def interpolate(self, x1, t):
        self.seen.append(t.detach().clone())
        return x1 + 1.0, torch.full_like(x1, 2.0)

    def sample(self, model, state):  # pragma: no cover - not used by the loss
        raise AssertionError("flow_matching_loss should not sample")


def _loss(defs, probe, schedule, batch=64):
    torch.manual_seed(0)
    return defs.flow_matching_loss(Bundle(probe, schedule), torch.rand(batch, 4), torch.rand(batch, 20))


@pytest.mark.points(1)
def check_scalar_that_backpropagates(defs):
    probe = Probe(lambda x, t: torch.zeros_like(x))
    loss = _loss(defs, probe, defs.FlowMatchingSchedule())
    assert isinstance(loss, torch.Tensor) and loss.ndim == 0, "flow_matching_loss must return a scalar tensor"
    loss.backward()
    assert probe.weight.grad is not None, "the loss does not backpropagate into policy.model"


@pytest.mark.points(1)
def check_one_uniform_time_per_row(defs):
    probe, schedule = Probe(), KnownSchedule()
    _loss(defs, probe, schedule, batch=4096)
    assert schedule.seen, "flow_matching_loss did not call policy.schedule.interpolate"
    t = schedule.seen[0].reshape(-1)
    assert t.numel() == 4096, f"interpolate got {t.numel()} times for a batch of 4096: draw one tau per row"
    assert t.min() >= 0 and t.max() <= 1, "tau fell outside [0, 1]: torch.rand draws U(0, 1), torch.randn does not"
    assert t.std() > 0.2, "tau hardly varies across the batch: draw a fresh tau for every row"
    assert abs(t.mean() - 0.5) < 0.03 and abs(t.std() - 0.2887) < 0.02, (
        f"tau should be uniform on [0, 1]; it has mean {t.mean():.2f} and std {t.std():.2f}")
    assert torch.equal(probe.calls[0]["t"].reshape(-1), t), "the model should be asked at the same tau that interpolate used"


@pytest.mark.points(1)
def check_mean_squared_error_on_the_velocity(defs):
    probe = Probe(lambda x, t: x * 0.0 + 0.5)
    loss = _loss(defs, probe, KnownSchedule()).item()
    assert probe.calls, "flow_matching_loss did not call policy.model"
    fed = probe.calls[0]["x"]
    assert torch.all(fed >= 1.0), "the model should be given x_t from interpolate, not the clean actions"
    if abs(loss - 2.25 * 64 * 20) < 1e-2:
        raise AssertionError("the loss sums the squared errors; take their mean")
    assert abs(loss - 2.25) < 1e-4, (
        f"with a predicted velocity of 0.5 and a target velocity of 2, the loss should be (2 - 0.5)^2 = 2.25; "
        f"got {loss:.4f} (is the target the velocity returned by interpolate?)")
