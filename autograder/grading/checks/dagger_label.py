"""Grading of Task 1 of P3 (label_with_expert).

Its public checks come from flappy.public_checks.dagger_label; the hidden ones are here.
"""

import pytest

# The public checks, graded here with the very code the student ran in the notebook.
from autograder.grading.checks.dagger_reference import reference_labels
from flappy.public_checks.dagger_label import (  # noqa: F401
    check_one_float32_chunk_per_state,
    check_the_experts_own_choice_where_it_chose,
    labels_of,
    mismatch,
    tilt_visited_states,
    visited_states,
)


@pytest.mark.points(1)
def check_asks_the_expert_it_is_given(defs):
    """On the hard course with two other experts, and in the tilt setting with its balancing expert, whose
    chunk depends on the states (the same function must serve both)."""
    from flappy import BalancingExpert, Expert

    visited = visited_states(learner_rule="random", beta=0.5, seed=23)
    for fields, who in (({"seed": 0, "rule": "lower"}, "the lower-gap expert it was given"),
                        ({"seed": 7, "rule": "random"}, "the random-gap expert it was given")):
        got = labels_of(defs, fields, visited)
        problem = mismatch(got, visited, reference_labels(Expert(**fields), visited), who)
        if problem and mismatch(got, visited, reference_labels(Expert(0, "upper"), visited), "") is None:
            problem = ("label_with_expert labels with an upper-gap expert of its own, not with the expert it is "
                       "given: call expert.plan_at on its first argument")
        if problem:
            raise AssertionError(problem)
    tilt = tilt_visited_states()
    try:
        got = labels_of(defs, {"seed": 0}, tilt, expert="BalancingExpert")
    except TypeError as error:
        raise AssertionError(f"in the tilt setting label_with_expert failed: {error}") from None
    problem = mismatch(got, tilt, reference_labels(BalancingExpert(0), tilt), "the tilt setting's balancing expert")
    if problem:
        raise AssertionError(f"in the tilt setting (section 6): {problem}")
