import pytest
import torch
from torch import nn

from flappy.policies import FlowMatchingPolicy, make_velocity_net
from flappy.training import TrainConfig, train
from flappy.unet import ConditionalUnet1D, SinusoidalPosEmb, TemporalNoisePredictor


def test_velocity_net_shapes_and_time_forms():
    net = make_velocity_net()
    x, s = torch.randn(5, 20), torch.rand(5, 4)
    assert net(x, s, torch.rand(5)).shape == (5, 20)
    assert torch.allclose(net(x, s, torch.full((5,), 0.3)), net(x, s, 0.3), atol=1e-6)
    with pytest.raises(ValueError, match=r"x must have shape \(B, 20\)"):
        net(torch.randn(5, 10), s, torch.rand(5))
    with pytest.raises(ValueError, match="state must have shape"):
        net(x, torch.rand(5, 3), torch.rand(5))


@pytest.mark.parametrize("blocks", [1, 2])
def test_unet_keeps_the_horizon_and_depends_on_time_and_state(blocks):
    torch.manual_seed(0)
    unet = ConditionalUnet1D(1, 4, 32, (16, 32, 64), blocks_per_stage=blocks)
    x = torch.randn(3, 1, 20)
    out = unet(x, torch.zeros(3), torch.zeros(3, 4))
    assert out.shape == (3, 1, 20)
    assert not torch.allclose(out, unet(x, torch.ones(3), torch.zeros(3, 4)))
    assert not torch.allclose(out, unet(x, torch.zeros(3), torch.ones(3, 4)))


def test_time_embedding_is_scaled_for_unit_interval():
    emb = SinusoidalPosEmb(32)
    near = (emb(torch.tensor([0.0])) - emb(torch.tensor([0.05]))).norm()
    assert near > 1.0  # unscaled, tau in [0, 1] would barely move the features


def test_train_config_validates_itself():
    with pytest.raises(ValueError, match="steps"):
        TrainConfig(steps=0)
    with pytest.raises(ValueError, match="ema_decay"):
        TrainConfig(ema_decay=1.5)
    with pytest.raises(ValueError, match="warmup_steps"):
        TrainConfig(steps=10, warmup_steps=20)
    with pytest.raises(ValueError, match="choice_weight"):
        TrainConfig(choice_weight=0)
    with pytest.raises(ValueError, match="choice_weight"):
        TrainConfig(choice_weight=2.5)
    config = TrainConfig(steps=100, lr=1.0, warmup_steps=10, final_lr_fraction=0.1)
    assert config.lr_at(0) == pytest.approx(0.1) and config.lr_at(9) == pytest.approx(1.0)
    assert config.lr_at(99) == pytest.approx(0.1, abs=1e-3)


def _mse(policy, states, actions):
    return ((policy(states) - actions) ** 2).mean()


def _tiny():
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(4, 8), nn.ReLU(), nn.Linear(8, 20))


def test_same_seed_same_training_and_the_loss_falls():
    states, actions = torch.rand(256, 4), torch.rand(256, 20)
    config = TrainConfig(steps=60, batch_size=32, lr=1e-2, warmup_steps=5, ema_decay=0.9, seed=3)
    a, b = _tiny(), _tiny()
    ra = train(a, _mse, states, actions, config, progress=False)
    rb = train(b, _mse, states, actions, config, progress=False)
    assert ra.losses == rb.losses
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    assert sum(ra.losses[-10:]) < sum(ra.losses[:10])
    rng_before = torch.random.get_rng_state()
    train(_tiny(), _mse, states, actions, TrainConfig(steps=2, warmup_steps=0), progress=False)
    assert torch.equal(rng_before, torch.random.get_rng_state())


@pytest.mark.parametrize(
    "loss_fn, message",
    [
        (lambda p, s, a: (p(s) - a) ** 2, "scalar tensor"),
        (lambda p, s, a: torch.tensor(1.0), "no gradient"),
        (lambda p, s, a: p(s).sum() * float("nan"), "became nan"),
    ],
)
def test_bad_losses_are_named(loss_fn, message):
    with pytest.raises((ValueError, FloatingPointError), match=message):
        train(_tiny(), loss_fn, torch.rand(8, 4), torch.rand(8, 20), TrainConfig(steps=2, warmup_steps=0),
              progress=False)


def test_flow_matching_policy_needs_a_schedule():
    with pytest.raises(TypeError, match="interpolate"):
        FlowMatchingPolicy(object())

    class Schedule:
        num_steps = 3

        def interpolate(self, x1, t):
            return x1, x1

        def sample(self, model, state):
            return torch.zeros(len(state), 20)

    policy = FlowMatchingPolicy(Schedule(), TemporalNoisePredictor(down_dims=(8, 16, 32)))
    assert policy(torch.rand(2, 4)).shape == (2, 20)


def test_the_channels_last_layers_compute_the_1d_convolutions():
    from flappy.unet import PointwiseConv, TemporalConv, TemporalConvTranspose, to_signal_2d

    torch.manual_seed(0)
    x = torch.randn(3, 8, 10)
    for layer, reference in [
        (TemporalConv(8, 16, 5, padding=2), nn.functional.conv1d),
        (TemporalConv(8, 16, 3, stride=2, padding=1), nn.functional.conv1d),
        (TemporalConvTranspose(8, 16, 4, stride=2, padding=1), nn.functional.conv_transpose1d),
    ]:
        out = layer(to_signal_2d(x))
        assert out.is_contiguous(memory_format=torch.channels_last)
        expected = reference(x, layer.weight.squeeze(2), layer.bias, stride=layer.stride[1], padding=layer.padding[1])
        assert torch.allclose(out.squeeze(2), expected, atol=1e-5)
    pointwise = PointwiseConv(8, 4)
    out = pointwise(to_signal_2d(x))
    expected = nn.functional.conv1d(x, pointwise.weight.unsqueeze(-1), pointwise.bias)
    assert out.shape == (3, 4, 1, 10) and torch.allclose(out.squeeze(2), expected, atol=1e-5)


def _without_learnt_part(net: TemporalNoisePredictor) -> TemporalNoisePredictor:
    """``net`` with its U-Net answering 0 everywhere: what is left is the preconditioning's own velocity."""
    for p in net.unet.parameters():
        nn.init.zeros_(p)
    return net


def test_the_preconditioned_velocity_is_the_best_one_for_gaussian_chunks():
    # With the U-Net silent, the network's velocity is E[x1 - x0 | x_t] for chunks x1 ~ N(m, s^2) per
    # height: the least-squares line through (x_t, x1 - x0), fitted here from samples at each time.
    torch.manual_seed(0)
    m, s = 0.5, 0.14
    net = _without_learnt_part(TemporalNoisePredictor(chunk_mean=m, chunk_std=s, down_dims=(8, 16, 32)))
    state = torch.rand(1, 4).expand(20000, 4)
    for t in (0.0, 0.3, 0.7, 0.95):
        x1, x0 = m + s * torch.randn(20000, 20), torch.randn(20000, 20)
        x_t = t * x1 + (1 - t) * x0
        a, b = x_t[:, 0], (x1 - x0)[:, 0]
        slope = ((a - a.mean()) * (b - b.mean())).mean() / a.var()
        fitted = b.mean() + slope * (a - a.mean())
        with torch.no_grad():
            velocity = net(x_t, state, t)[:, 0]
        assert (velocity - fitted).abs().max() < 0.03, t


def test_the_preconditioned_flow_carries_noise_to_the_chunks_spread():
    # Integrating that velocity from noise ends on N(m, s^2): the straight flow of a Gaussian is exact.
    # Heun's steps (second order) rather than Euler's: Euler's own error in the spread shrinks only as 1/steps
    # (-0.005 at 100 steps), so it would take hundreds of steps to tell the flow's error from the integrator's.
    torch.manual_seed(1)
    m, s = 0.5, 0.14
    net = _without_learnt_part(TemporalNoisePredictor(chunk_mean=m, chunk_std=s, down_dims=(8, 16, 32)))
    x, state, steps = torch.randn(1000, 20), torch.rand(1000, 4), 25
    with torch.no_grad():
        for i in range(steps):
            ahead = net(x, state, i / steps)
            behind = net(x + ahead / steps, state, (i + 1) / steps)
            x = x + (ahead + behind) / (2 * steps)
    assert abs(float(x.mean()) - m) < 0.005
    assert abs(float(x.std()) - s) < 0.005


def test_the_chunk_statistics_the_network_assumes_are_the_experts():
    from flappy import recipes
    from flappy.demos import collect_demos
    from flappy.policies import CHUNK_MEAN, CHUNK_STD

    for mode in ("easy", "hard"):
        actions = collect_demos(mode, recipes.DEMO_EPISODES, recipes.DEMO_SEED, progress=False).actions
        assert abs(float(actions.mean()) - CHUNK_MEAN) < 0.03, mode
        assert abs(float(actions.std()) - CHUNK_STD) / CHUNK_STD < 0.25, mode


def test_the_preconditioning_needs_both_statistics():
    with pytest.raises(ValueError, match="chunk_mean and chunk_std go together"):
        TemporalNoisePredictor(chunk_mean=0.5)
    with pytest.raises(ValueError, match="chunk_std > 0"):
        TemporalNoisePredictor(chunk_mean=0.5, chunk_std=0.0)


def _drawn_states(states, actions, config):
    seen = []

    def recording(policy, batch_states, batch_actions):
        seen.append(batch_states.clone())
        return _mse(policy, batch_states, batch_actions)

    train(_tiny(), recording, states, actions, config, progress=False)
    return torch.cat(seen)


def test_the_pairs_where_the_bird_picks_a_gap_are_drawn_choice_weight_times_as_often():
    from flappy.demos import CHOICE_NEAR, choice_pairs

    # 100 pairs: 20 approach a double pipe closely (gap 1 != gap 2, distance < CHOICE_NEAR), 80 do not
    # (a single pipe, or a double pipe still far off).
    states = torch.rand(100, 4) * 0.3
    states[:, 2] = states[:, 1]
    states[:20, 2] += 0.2
    states[20:40, 0] = CHOICE_NEAR + 0.1
    states[20:40, 2] += 0.2
    assert choice_pairs(states.numpy()).sum() == 20
    actions = torch.rand(100, 20)
    config = TrainConfig(steps=400, batch_size=64, warmup_steps=0, choice_weight=5)
    drawn = _drawn_states(states, actions, config)
    share = float(choice_pairs(drawn.numpy()).mean())
    assert share == pytest.approx(20 * 5 / (80 + 20 * 5), abs=0.02)
    assert torch.equal(drawn, _drawn_states(states, actions, config))  # seeded


def test_a_choice_weight_of_one_draws_the_batches_of_before():
    # Trainings without the weight (BC, DAgger) draw exactly the minibatches they always drew.
    states, actions = torch.rand(50, 4), torch.rand(50, 20)
    config = TrainConfig(steps=5, batch_size=8, warmup_steps=0, seed=4)
    indices = torch.Generator().manual_seed(4)
    expected = torch.cat([states[torch.randint(50, (8,), generator=indices)] for _ in range(5)])
    assert torch.equal(_drawn_states(states, actions, config), expected)
