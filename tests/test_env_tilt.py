"""Problem 3's tilt setting: a bird that must keep its balance, its expert, and the one labelling call."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flappy
from flappy import BalancingExpert, Expert, FlappyTiltEnv, evaluate
from flappy.dagger import Visited, collect_visited
from flappy.demos import collect_demos
from flappy.env import FlappyEnv
from flappy.env_tilt import tilt_from_states
from flappy.expert_tilt import balancing_chunks
from flappy.physics import DT, MAX_STEPS, TILT_INSTABILITY, TILT_LIMIT, TILT_START_SPREAD
from flappy.settings import check_expert, make_env


def test_the_gymnasium_checker_passes_and_the_id_carries_the_settings_own_version():
    check_env(FlappyTiltEnv())
    env = gym.make(f"flappy/FlappyTilt-v{flappy.TILT_ENV_VERSION}")
    assert isinstance(env.unwrapped, FlappyTiltEnv)
    assert env.observation_space.shape == (6,) and env.action_space.shape == (1,)
    assert "Version history" in FlappyTiltEnv.__doc__ and "tilt" in FlappyTiltEnv.__doc__


def test_an_episode_starts_tilted_from_its_seed_and_replays_step_for_step():
    first, again = FlappyTiltEnv(), FlappyTiltEnv()
    obs, _ = first.reset(seed=11)
    assert np.array_equal(obs, again.reset(seed=11)[0])
    assert abs(first.tilt) <= TILT_START_SPREAD and first.tilt != 0.0 and first.tilt_rate == 0.0
    tilt, rate = tilt_from_states(obs[None])
    assert tilt[0] == pytest.approx(first.tilt, abs=1e-6) and rate[0] == 0.0
    assert FlappyTiltEnv().reset(seed=12)[0][4] != obs[4]
    expert = BalancingExpert(0)
    for _ in range(60):
        action = float(expert.plan(first)[0])
        assert np.array_equal(first.step(action)[0], again.step(action)[0])


def test_level_is_unstable_a_bird_left_alone_tips_over_and_the_tilt_grows_as_the_model_says():
    env = FlappyTiltEnv()
    env.reset(seed=3)
    tilts = [env.tilt]
    terminated = False
    while not terminated:
        _, _, terminated, truncated, info = env.step(0.5)  # no torque
        assert not truncated
        tilts.append(env.tilt)
    assert info["crash"] == "tilt" and abs(env.tilt) > TILT_LIMIT and env.steps < 150
    # Away from the climbs, a small tilt grows about as exp(sqrt(TILT_INSTABILITY) t).
    grown = abs(tilts[30]) / abs(tilts[0])
    assert 0.3 * np.exp(np.sqrt(TILT_INSTABILITY) * 30 * DT) < grown < 3.0 * np.exp(np.sqrt(TILT_INSTABILITY) * 30 * DT)


def test_the_balancing_expert_flies_every_evaluation_course():
    result = evaluate(BalancingExpert(0), "tilt", n_episodes=50, seed=0, progress=False)
    assert result.lengths.min() == MAX_STEPS and set(result.crashes) == {None}


def test_the_experts_chunk_cancels_the_pull_and_levels_the_bird_on_the_model():
    level = balancing_chunks([0.0], [0.0])
    assert np.all(level == 0.5)
    # On the tilt's own model the chunk brings a small tilt back toward level, monotonically for a
    # critically damped spring started at rest.
    chunk = balancing_chunks([0.1], [0.0])[0]
    assert chunk[0] < 0.5
    tilt, rate = 0.1, 0.0
    for command in chunk:
        rate += DT * (TILT_INSTABILITY * np.sin(tilt) + 3.0 * (2 * command - 1))
        tilt += DT * rate
        assert 0.0 <= tilt <= 0.1
    assert tilt < 0.05
    np.testing.assert_allclose(balancing_chunks([-0.1], [0.0]), 1.0 - balancing_chunks([0.1], [0.0]), atol=1e-6)


def test_one_labelling_call_serves_both_experts_at_a_learners_states():
    # expert.plan_at(layout, bird_x, states) is the call Problem 3's students write, in both settings.
    tilt_expert, learner = BalancingExpert(0), (lambda states: np.full((len(states), 20), 0.45, np.float32))
    visited = collect_visited(learner, tilt_expert, "tilt", n_episodes=2, beta=0.0, seed=1, progress=False)
    assert visited.states.shape[1] == 6 and visited.layout(visited.layout_keys[0]).mode == "hard"
    rows = visited.layout_keys == visited.layout_keys[0]
    labels = tilt_expert.plan_at(visited.layout(visited.layout_keys[0]), visited.bird_x[rows], visited.states[rows])
    np.testing.assert_array_equal(labels, balancing_chunks(*tilt_from_states(visited.states[rows])))
    assert labels[-1, 0] != labels[0, 0]  # the learner tipped: its last states ask for another correction
    with pytest.raises(TypeError, match=r"plan_at\(layout, bird_x, states\)"):
        tilt_expert.plan_at(visited.layout(visited.layout_keys[0]), visited.bird_x[rows])
    hard_expert = Expert(0, "upper")
    env = FlappyEnv("hard")
    env.reset(seed=2)
    x = np.array([env.bird_position[0]])
    assert np.array_equal(hard_expert.plan_at(env.layout, x, env._observation()[None]), hard_expert.plan_at(env.layout, x))


def test_each_setting_takes_its_own_expert_and_shapes():
    with pytest.raises(TypeError, match="BalancingExpert"):
        check_expert(Expert(0, "upper"), "tilt")
    with pytest.raises(TypeError, match="Expert"):
        collect_visited(BalancingExpert(0), BalancingExpert(0), "hard", n_episodes=1, progress=False)
    with pytest.raises(ValueError, match="rule is 'upper'"):
        collect_demos("tilt", 1, rule="random", cache=False, progress=False)
    demos = collect_demos("tilt", 2, cache=False, progress=False)
    assert demos.states.shape == (2000, 6) and demos.actions.shape == (2000, 20)
    with pytest.raises(ValueError, match=r"expected \(3, 6\)"):
        Visited("tilt", np.zeros((3, 4), np.float32), np.zeros((3, 20), np.float32), np.zeros(3, np.int64),
                np.zeros(3), np.zeros(3, np.int64), np.zeros(3, bool))
    with pytest.raises(ValueError, match="torque command 1.5 is outside"):
        _stepped(1.5)


def _stepped(action):
    env = make_env("tilt")
    env.reset(seed=0)
    env.step(action)


def test_the_tilt_is_drawn_on_the_frame():
    env = FlappyTiltEnv(render_mode="rgb_array")
    env.reset(seed=0)
    level = env.render()
    env.tilt = 0.4
    assert level.shape == env.render().shape and not np.array_equal(level, env.render())


def test_the_numbers_problem_3_and_the_docs_state_are_the_environments():
    from autograder.course.paths import P3_NOTEBOOK, RELEASE_DIR, SOURCE_DIR

    efold_steps = round(1.0 / np.sqrt(TILT_INSTABILITY) / DT)
    for path in (SOURCE_DIR / P3_NOTEBOOK, RELEASE_DIR / P3_NOTEBOOK):
        text = " ".join(path.read_text().replace('\\n",\n', " ").replace('"', " ").split())
        assert f"Past a tilt of {TILT_LIMIT:g} radians" in text, path
        assert f"by a factor e about every {efold_steps} steps" in text, path
    docs = " ".join((Path(__file__).parents[1] / "docs" / "environment.md").read_text().split())
    assert f"e-fold every {efold_steps} steps" in docs and f"a tilt past {TILT_LIMIT:g} radians" in docs
