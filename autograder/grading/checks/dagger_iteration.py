"""Grading of Task 3 of P3 (dagger_iteration).

Its public checks come from flappy.public_checks.dagger_iteration; the hidden ones are here.
"""

import numpy as np
import pytest

from autograder.grading.checks.dagger_reference import reference_labels

# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.dagger_aggregate import data
from flappy.public_checks.dagger_iteration import (  # noqa: F401
    check_adds_the_labelled_rollout_of_the_first_iteration,
    check_config,
    iterated,
    iteration_problem,
)


def reference_pieces(old, visited):
    """Tasks 1 and 2 done right, for a hand-in whose own raise: Task 3 is graded on the iteration alone."""
    from flappy import Expert
    from flappy.public_checks.dagger_iteration import EXPERT

    labels = reference_labels(Expert(**EXPERT), visited)
    return np.concatenate([old[0], visited.states]), np.concatenate([old[1], labels])


@pytest.mark.points(1)
def check_beta_decays_over_the_iterations(defs):
    config, old = check_config(), data(15, 2)
    for iteration in (1, 3):
        states, actions = iterated(defs, config, iteration, old)
        problem = iteration_problem(defs, states, actions, old, config, iteration, reference_pieces)
        if problem:
            raise AssertionError(problem)


@pytest.mark.points(1)
def check_follows_the_config_it_is_given(defs):
    config, old = check_config(episodes_per_iteration=3, beta0=0.9, beta_decay=0.3, seed=9), data(10, 4)
    states, actions = iterated(defs, config, 1, old)
    problem = iteration_problem(defs, states, actions, old, config, 1, reference_pieces)
    if problem:
        raise AssertionError(f"with config {config.episodes_per_iteration} episodes, beta0 {config.beta0}, "
                             f"beta_decay {config.beta_decay}, seed {config.seed}: {problem}")
