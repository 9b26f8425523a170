import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from flappy import ACTION_CHUNK, ENV_VERSION, EXECUTE_STEPS, MAX_STEPS, Expert, FlappyEnv, make_env
from flappy.expert import FEW_EPISODES
from flappy.layout import DIVIDER_HALF_HEIGHT, generate_layout


def test_exported_constants():
    assert (ACTION_CHUNK, EXECUTE_STEPS, MAX_STEPS) == (20, 10, 1000)


@pytest.mark.parametrize("mode", ["easy", "hard"])
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_check_env(mode, render_mode):
    env = gym.make(f"flappy/Flappy{mode.capitalize()}-v{ENV_VERSION}", render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning from the checker is a failure here
        check_env(env.unwrapped, skip_render_check=render_mode is None)


@pytest.mark.parametrize("mode", ["easy", "hard"])
def test_same_seed_same_episode_step_for_step(mode):
    def run(seed):
        env = make_env(mode)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        seen = [obs]
        for _ in range(300):
            obs, _, terminated, truncated, _ = env.step(rng.uniform(0.3, 0.7, size=1).astype(np.float32))
            seen.append(obs)
            if terminated or truncated:
                break
        return np.array(seen)

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


@pytest.mark.parametrize("mode", ["easy", "hard"])
def test_observation_is_float32_in_unit_box(mode):
    env = make_env(mode)
    obs, info = env.reset(seed=3)
    expert = Expert(0)
    for _ in range(400):
        assert obs.dtype == np.float32 and obs.shape == (4,)
        assert np.all((obs >= 0) & (obs <= 1))
        obs, reward, terminated, truncated, info = env.step(expert.plan(env)[:1])
        assert reward == 1.0
    assert set(info) >= {"crash", "pipes_passed", "next_pipe", "step", "layout"}


def test_easy_has_single_gaps_and_gap2_equals_gap1():
    env = make_env("easy")
    env.reset(seed=1)
    assert all(not p.is_double for p in env.layout.pipes)
    obs, *_ = env.step(0.5)
    assert obs[1] == obs[2]


def test_hard_alternates_single_and_double_and_midpoint_is_on_the_divider():
    layout = generate_layout("hard", 12345)
    kinds = [p.is_double for p in layout.pipes]
    assert kinds == [i % 2 == 1 for i in range(len(kinds))]
    for pipe in layout.pipes:
        if pipe.is_double:
            (label, bottom, top) = pipe.blocks()[1]
            assert label == "divider"
            assert bottom < pipe.midpoint < top
            assert top - bottom == pytest.approx(2 * DIVIDER_HALF_HEIGHT)
            # the approach height (the previous gap) is no hint: it is close to the midpoint
    for prev, pipe in zip(layout.pipes, layout.pipes[1:]):
        if pipe.is_double:
            assert abs(pipe.midpoint - prev.gaps[0]) <= 0.02 + 1e-9


def test_crash_causes_are_reported():
    env = make_env("easy")
    env.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(0.0)
    assert info["crash"] == "floor"
    env.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(1.0)
    assert info["crash"] == "ceiling"


def test_truncated_at_max_steps():
    env = make_env("hard")
    env.reset(seed=5)
    expert = Expert(0)
    truncated = terminated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(expert.plan(env)[0])
    assert truncated and not terminated and info["step"] == MAX_STEPS


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1.5, -0.1, [0.2, 0.3]])
def test_bad_actions_raise_a_clear_error(bad):
    env = make_env("hard")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="target height|one target height"):
        env.step(bad)


def test_tiny_rounding_outside_the_bounds_is_clipped():
    env = make_env("hard")
    env.reset(seed=0)
    env.step(1.0 + 1e-7)
    env.step(-1e-7)


def test_unknown_mode_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown mode 'medium'.*'easy', 'hard'"):
        FlappyEnv("medium")


def test_step_after_the_end_raises():
    env = make_env("easy")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0.5)
    env.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, _, _ = env.step(0.0)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0.5)


def test_render_gives_rgb_frames_without_a_display():
    env = FlappyEnv("hard", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    with_plan = env.render_frame(plan=np.full(20, 0.9))
    assert not np.array_equal(frame, with_plan)
    assert FlappyEnv("hard").render() is None


def test_help_on_the_environment_shows_its_spaces_and_its_versions():
    doc = FlappyEnv.__doc__
    assert "Box(0, 1, (4,), float32)" in doc and "Box(0, 1, (1,), float32)" in doc
    assert f"v{ENV_VERSION}:" in doc and "v1:" in doc


@pytest.mark.parametrize("rule", ["random", "upper"])
def test_the_experts_batch_plans_each_episode_as_it_plans_it_alone_bit_for_bit(rule):
    # plan_batch computes every episode's chunk in one array operation (demonstrations plan every step of
    # every episode); it must give exactly the chunks of plan, at any point of any course.
    expert = Expert(3, rule)
    envs = [make_env(mode) for mode in ("hard", "easy", "hard", "hard") * 2]
    assert len(envs) >= FEW_EPISODES, "the batch takes the path of many episodes, then, as they end, of a few"
    for seed, env in enumerate(envs):
        env.reset(seed=seed)
    for step in range(2 * MAX_STEPS):  # to the end of every course, past its last pipe
        for offset, env in enumerate(envs):
            if not env.unwrapped.done and (step + offset) % 3:  # the birds at different points of their courses
                env.unwrapped.advance(float(expert.plan(env)[0]))
        live = [env for env in envs if not env.unwrapped.done]
        if not live:
            break
        assert np.array_equal(expert.plan_batch(live), np.stack([expert.plan(env) for env in live]))
    assert all(env.unwrapped.steps == MAX_STEPS for env in envs), "the expert flies every course to its end"
    assert expert.plan_batch([]).shape == (0, ACTION_CHUNK)
    with pytest.raises(RuntimeError, match="call env.reset"):
        expert.plan_batch([make_env("hard")])
