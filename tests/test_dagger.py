"""Problem 3's library: the learner's rollouts, recorded so that the expert can label them."""

import dataclasses

import numpy as np
import pytest
import torch

from flappy import Expert
from flappy.dagger import DaggerConfig, Visited, collect_visited, first_steps, library_object, run_dagger
from flappy.demos import collect_demos
from flappy.env import FlappyEnv
from flappy.public_checks import library_object as library_object_for
from flappy.public_checks.dagger_label import query_starts
from flappy.training import TrainConfig


def test_the_expert_labels_its_own_flight_with_the_chunks_it_flew():
    # Where the expert chose the chunk, its plan at that place is that very chunk.
    expert = Expert(0, "upper")
    visited = collect_visited(expert, expert, "hard", n_episodes=2, beta=0.0, seed=4, progress=False)
    starts = np.flatnonzero(query_starts(visited))
    for row in starts[:200]:
        label = expert.plan_at(visited.layout(visited.layout_keys[row]), [visited.bird_x[row]])[0]
        np.testing.assert_allclose(label, visited.chunks[row], atol=1e-6)


def test_plan_at_is_plan_wherever_the_bird_is():
    expert = Expert(3, "random")
    env = FlappyEnv("hard")
    env.reset(seed=5)
    for target in np.linspace(0.2, 0.8, 40):  # a bird far off the expert's path
        env.advance(float(target))
        x, _ = env.bird_position
        np.testing.assert_array_equal(expert.plan_at(env.layout, [x])[0], expert.plan(env))


def test_rollouts_are_seeded_and_beta_is_the_experts_share_of_the_queries():
    learner, expert = Expert(5, "lower"), Expert(0, "upper")
    first = collect_visited(learner, expert, "hard", n_episodes=3, beta=0.4, seed=8, progress=False)
    again = collect_visited(learner, expert, "hard", n_episodes=3, beta=0.4, seed=8, progress=False)
    for field in dataclasses.fields(Visited):
        assert np.array_equal(np.asarray(getattr(first, field.name)), np.asarray(getattr(again, field.name)))
    for beta, share in ((0.0, 0.0), (1.0, 1.0)):
        visited = collect_visited(learner, expert, "hard", n_episodes=2, beta=beta, seed=8, progress=False)
        assert visited.expert_in_control.mean() == share
    starts = query_starts(first)
    assert 0.25 < first.expert_in_control[starts].mean() < 0.55
    # One row per step, the bird moving 0.01 a step along its own course.
    for episode in np.unique(first.episode):
        rows = first.episode == episode
        assert len(set(first.layout_keys[rows])) == 1
        np.testing.assert_allclose(np.diff(first.bird_x[rows]), 0.01, atol=1e-6)


def test_settings_and_records_say_what_is_wrong():
    with pytest.raises(ValueError, match="beta_decay must lie in"):
        DaggerConfig(beta_decay=1.5)
    with pytest.raises(ValueError, match="iterations must be a whole number"):
        DaggerConfig(iterations=0)
    with pytest.raises(ValueError, match="Visited.chunks has shape"):
        Visited("hard", np.zeros((3, 4), np.float32), np.zeros((2, 20), np.float32), np.zeros(3, np.int64),
                np.zeros(3), np.zeros(3, np.int64), np.zeros(3, bool))
    with pytest.raises(ValueError, match="beta is the expert's share"):
        collect_visited(Expert(0), Expert(0, "upper"), beta=2.0, progress=False)
    with pytest.raises(TypeError, match="expert must be a flappy Expert"):
        collect_visited(Expert(0), "upper", progress=False)
    with pytest.raises(ValueError, match="no library object"):
        library_object("Layout")
    with pytest.raises(ValueError, match=r"n_steps must lie in \[1, "):
        first_steps(collect_demos("hard", 1, 0, rule="upper", progress=False), 0)


def test_library_objects_are_built_from_data_alone():
    config = DaggerConfig(iterations=2, train=TrainConfig(steps=7, warmup_steps=0))
    again = library_object("DaggerConfig", **dataclasses.asdict(config))
    assert again == config
    assert repr(library_object_for(object(), "Expert", seed=2, rule="lower")) == "Expert(seed=2, rule='lower')"


def test_the_loop_trains_a_fresh_learner_on_everything_each_iteration():
    calls = []

    def iteration(policy, states, actions, expert, index, config):
        calls.append((index, len(states)))
        return np.concatenate([states, states[:5]]), np.concatenate([actions, actions[:5]])

    states, actions = first_steps(collect_demos("hard", 1, 0, rule="upper", progress=False), 30)
    config = DaggerConfig(iterations=2, train=TrainConfig(steps=3, batch_size=8, warmup_steps=0))
    policy, history = run_dagger(iteration, lambda: torch.nn.Sequential(torch.nn.Linear(4, 20), torch.nn.Sigmoid()),
                                 lambda p, s, a: ((p(s) - a) ** 2).mean(), states, actions, Expert(0, "upper"),
                                 config, evaluate_episodes=1, progress=False)
    assert calls == [(0, 30), (1, 35)]
    assert [h.labels for h in history] == [30, 35, 40]
    assert [h.iteration for h in history] == [0, 1, 2]


def test_the_graders_learner_answers_the_students_rollouts_only_up_to_its_episodes():
    from autograder.grading.worker_client import refuse_unexpected_sizes
    from autograder.grading.protocol import Refused

    asked = [[(300, 4), (300, 20)]]  # the check sent 300 pairs; its learner flies 6 episodes at a time
    refuse_unexpected_sizes(object(), [np.zeros((6, 4), np.float32)], {}, asked, rollout_batches=6)
    refuse_unexpected_sizes(object(), [np.zeros((300, 4), np.float32)], {}, asked, rollout_batches=6)
    for shape in ((7, 4), (6, 40), (5000, 4)):
        with pytest.raises(Refused, match="which the grader refuses"):
            refuse_unexpected_sizes(object(), [np.zeros(shape, np.float32)], {}, asked, rollout_batches=6)
    with pytest.raises(Refused):  # without a rollout the batch is the check's alone
        refuse_unexpected_sizes(object(), [np.zeros((6, 4), np.float32)], {}, asked)


def test_bc_on_as_many_pairs_trains_one_learner_per_iteration_on_the_first_pairs():
    from flappy.dagger import DaggerIteration, as_many_pairs
    from flappy.rollout import EvalResult

    demos = collect_demos("tilt", 2, progress=False)
    start = EvalResult("tilt", 0, np.array([7]))
    history = [DaggerIteration(0, 250, start, 0.0), DaggerIteration(1, 900, None, 0.0),
               DaggerIteration(2, 1500, None, 0.0)]
    config = DaggerConfig(mode="tilt", train=TrainConfig(steps=3, batch_size=16, warmup_steps=0)).with_seed(2)
    assert config.seed == 2 and config.train.seed == 2 and config.rollout_seed(1) == 2001
    def learner():
        from flappy.recipes import TILT_STATE_DIM

        net = torch.nn.Sequential(torch.nn.Linear(TILT_STATE_DIM, 20), torch.nn.Sigmoid())
        return net

    def loss(policy, states, actions):
        return ((policy(states) - actions) ** 2).mean()

    results = as_many_pairs(history, demos, learner, loss, config, evaluate_episodes=2, progress=False)
    assert list(results) == [250, 900, 1500] and results[250] is start
    assert all(r.mode == "tilt" and len(r.lengths) == 2 for r in (results[900], results[1500]))
    again = as_many_pairs(history, demos, learner, loss, config, evaluate_episodes=2, progress=False)
    assert np.array_equal(again[1500].lengths, results[1500].lengths)
