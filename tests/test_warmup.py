"""The 2-D warm-up: with a correct schedule, 20 Euler steps split the particles, 1 step lands on the mean."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from flappy import warmup  # noqa: E402
from flappy.training import TrainConfig  # noqa: E402


class FlowMatchingSchedule:
    """The reference answer of the P2 notebook, called the way the warm-up calls the student's."""

    def __init__(self, action_dim: int = 20, num_steps: int = 20):
        self.action_dim = action_dim
        self.num_steps = num_steps

    def interpolate(self, x1, t):
        noise = torch.randn_like(x1)
        t = t.reshape(-1, 1)
        return t * x1 + (1.0 - t) * noise, x1 - noise

    @torch.no_grad()
    def sample(self, model, state):
        batch = state.shape[0]
        x = torch.randn(batch, self.action_dim, device=state.device)
        dt = 1.0 / self.num_steps
        for i in range(self.num_steps):
            x = x + dt * model(x, state, torch.full((batch,), i * dt, device=state.device))
        return x.clamp(0.0, 1.0)


def flow_matching_loss(policy, states, actions):
    t = torch.rand(actions.shape[0], device=actions.device)
    x_t, velocity = policy.schedule.interpolate(actions, t)
    return F.mse_loss(policy.model(x_t, states, t), velocity)


@pytest.fixture(scope="module")
def run():
    return warmup.run_warmup(FlowMatchingSchedule(action_dim=2, num_steps=20), flow_matching_loss, seed=0)


def test_the_data_has_two_modes_inside_the_unit_square():
    states, points = warmup.two_modes(n=2000, seed=0)
    assert states.shape == (2000, 1) and points.shape == (2000, 2) and not states.any()
    assert points.min() > 0 and points.max() < 1
    left, right = warmup.mode_shares(points)
    assert left + right > 0.99 and 0.45 < left < 0.55


def test_twenty_euler_steps_split_the_particles_between_the_modes(run):
    left, right = warmup.mode_shares(warmup.sample_2d(run.policy, n=1000, num_steps=20, seed=1))
    assert 0.3 <= left <= 0.7 and 0.3 <= right <= 0.7
    assert left + right > 0.8


def test_one_euler_step_lands_on_the_mean(run):
    points = warmup.sample_2d(run.policy, n=1000, num_steps=1, seed=1)
    left, right = warmup.mode_shares(points)
    assert left < 0.1 and right < 0.1
    assert np.median(np.linalg.norm(points - warmup.MODES.mean(0), axis=1)) < 0.1


def test_the_mse_regressor_sits_at_the_midpoint(run):
    point = warmup.regressor_point(run.regressor)
    np.testing.assert_allclose(point, warmup.MODES.mean(0), atol=0.05)


def test_sampling_leaves_the_schedule_as_it_was(run):
    warmup.sample_2d(run.policy, n=10, num_steps=3)
    warmup.flow_paths_2d(run.policy, n=10, num_steps=5)
    assert run.policy.schedule.num_steps == 20


def test_the_sampler_is_watched_at_its_own_times(run):
    taus, xs = warmup.flow_paths_2d(run.policy, n=16, num_steps=5, seed=0)
    np.testing.assert_allclose(taus, [0, 0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-6)
    assert xs.shape == (6, 16, 2)
    np.testing.assert_array_equal(xs[-1], warmup.sample_2d(run.policy, n=16, num_steps=5, seed=0))


def test_same_seed_same_result_other_seed_other_result():
    short = TrainConfig(steps=40, batch_size=64, lr=1e-2, warmup_steps=0)

    def once(seed):
        policy, losses = warmup.train_flow_2d(FlowMatchingSchedule(action_dim=2), flow_matching_loss, seed=seed,
                                              config=short)
        return losses.losses, warmup.sample_2d(policy, n=32, num_steps=4, seed=seed)

    (a, sa), (b, sb), (c, sc) = once(0), once(0), once(1)
    assert a == b and np.array_equal(sa, sb)
    assert a != c and not np.array_equal(sa, sc)


def test_a_schedule_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="action_dim=2"):
        warmup.train_flow_2d(FlowMatchingSchedule(action_dim=20), flow_matching_loss)


def test_the_figures_draw_headless(run):
    import matplotlib.pyplot as plt

    field = warmup.plot_velocity_field(run.policy, taus=(0.0, 0.5, 0.9), n=100)
    assert isinstance(field, Figure) and len(field.axes) == 3
    assert [ax.get_title() for ax in field.axes][0].startswith("tau = 0")
    particles = warmup.plot_particles(run.policy, run.regressor, n=100)
    assert isinstance(particles, Figure) and len(particles.axes) == 8
    assert [ax.get_title() for ax in particles.axes[:4]] == ["1 Euler step", "2 Euler steps", "5 Euler steps",
                                                             "20 Euler steps"]
    assert "MSE regressor" in particles._suptitle.get_text()
    plt.close("all")


def test_the_lines_through_a_point_show_the_mean_slope_turning_to_one_mode():
    import matplotlib

    matplotlib.use("Agg")
    fig = warmup.plot_lines_through_a_point(seed=0)
    early, late = (ax.get_title() for ax in fig.axes)
    assert "lines pass here" in early and "mean velocity" in late
    # Early, as many lines go up as down; late, nearly all lines through the point go up.
    assert "14 lines pass here, 7 of them" in early and "30 of them to the upper mode" in late
