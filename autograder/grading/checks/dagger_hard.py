"""P3 end to end: DAgger with the student's dagger_iteration (their labels, their aggregation) flies hard.

``dagger_with`` is the loop of both of P3's end-to-end tasks (this one, and checks/dagger_tilt.py), and
``graded_dagger`` their check.

The loop is the grader's: it trains a fresh learner of its own (checks/dagger_reference.py) on the
data so far, hands it to the student's dagger_iteration in the worker, whose rollouts
call it for their chunks, and takes back the aggregated data. The last learner flies the
evaluation courses here.
"""

import dataclasses

import numpy as np
import pytest

from autograder.course.thresholds import DAGGER_HARD_MIN_MEAN, EVAL_SEED, TRAIN_SEED


def _data_back(value, before: int, state_dim: int):
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise AssertionError(f"dagger_iteration returned {type(value).__name__}, not two arrays: return "
                             "(states, actions), all the data so far")
    states, actions = (np.asarray(v, dtype=np.float32) for v in value)
    n = len(states)
    if states.shape != (n, state_dim) or actions.shape != (n, 20) or n < before:
        raise AssertionError(f"dagger_iteration returned states {states.shape} and actions {actions.shape} from "
                             f"{before} pairs; it must return (N, {state_dim}) and (N, 20) with N >= {before}")
    if not (np.isfinite(states).all() and np.isfinite(actions).all()):
        raise AssertionError("dagger_iteration returned NaN or infinite values")
    return states, np.clip(actions, 0.0, 1.0)


def dagger_with(defs, config, seed: int):
    """The grader's DAgger loop around the student's iteration: ``(EvalResult, TrainResult of the last learner)``."""
    import torch

    from autograder.grading.checks.dagger_reference import GradersLearner, squared_error
    from flappy import evaluate
    from flappy.recipes import start_of_dagger
    from flappy.public_checks import library_object
    from flappy.settings import STATE_DIMS
    from flappy.training import train

    states, actions = start_of_dagger(progress=False, setting=config.mode)
    if config.mode == "tilt":
        expert = library_object(defs, "BalancingExpert", seed=0)
    else:
        expert = library_object(defs, "Expert", seed=0, rule="upper")
    settings = library_object(defs, "DaggerConfig", **dataclasses.asdict(config))
    train_config = dataclasses.replace(config.train, seed=seed)
    for done in range(config.iterations + 1):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            learner = GradersLearner(rollout_batch=config.episodes_per_iteration,
                                     state_dim=STATE_DIMS[config.mode])
        run = train(learner, squared_error, states, actions, train_config, progress=False)
        if done == config.iterations:
            break
        states, actions = _data_back(defs.dagger_iteration(learner, states, actions, expert, done, settings),
                                     len(states), STATE_DIMS[config.mode])
    return evaluate(learner, config.mode, n_episodes=50, seed=EVAL_SEED, progress=False, record_paths=True), run


def graded_dagger(defs, pytestconfig, record_property, task: str, config, pass_mark: float, what: str,
                  policy: str, expert, where: str) -> None:
    """One of P3's end-to-end checks: the grader's loop with ``config``, its flight recorded and held to
    ``pass_mark``; ``what`` names the learner in the messages, ``where`` the setting it flew."""
    from autograder.grading.measurements import describe_episodes, flight_figure
    from autograder.grading.training_cache import episodes_once

    result, losses = episodes_once(pytestconfig.getoption("--notebook"), task, config, TRAIN_SEED,
                                   lambda: dagger_with(defs, config, TRAIN_SEED))
    record_property("measured", describe_episodes(result, what))
    record_property("figure", flight_figure(result, pass_mark, policy, expert))
    assert result.mean >= pass_mark, (
        f"{what} flew {result.summary()} {where}; it should reach {pass_mark:g} "
        f"(final training loss {sum(losses[-50:]) / 50:.5f})")


@pytest.mark.points(4)
def check_dagger_flies_the_hard_course(defs, pytestconfig, record_property):
    from flappy import Expert
    from flappy.recipes import DAGGER, DAGGER_RULE

    graded_dagger(defs, pytestconfig, record_property, "dagger_hard", DAGGER, DAGGER_HARD_MIN_MEAN,
                  "DAgger's last learner, trained on the data of your dagger_iteration,", "DAgger's last learner",
                  Expert(rule=DAGGER_RULE), "on the hard course")
