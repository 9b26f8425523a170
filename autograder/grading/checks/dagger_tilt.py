"""P3 end to end in the tilt setting: DAgger with the student's dagger_iteration keeps the bird level.

The same loop as the hard course's (checks/dagger_hard.py), with the balancing expert, the
grader's learner reading six numbers, and ``TILT_DAGGER``. BC on that expert's own
demonstrations tips over at any amount of them, so only labels at the learner's own
states (the student's labelling, aggregation and rollouts) pass.
"""

import pytest

from autograder.course.thresholds import DAGGER_TILT_MIN_MEAN, TRAIN_SEED
from autograder.grading.checks.dagger_hard import dagger_with


@pytest.mark.points(4)
def check_dagger_keeps_the_tilting_bird_level(defs, pytestconfig, record_property):
    from autograder.grading.measurements import describe_episodes, flight_figure
    from autograder.grading.training_cache import episodes_once
    from flappy import BalancingExpert
    from flappy.recipes import TILT_DAGGER

    result, losses = episodes_once(pytestconfig.getoption("--notebook"), "dagger_tilt", TILT_DAGGER, TRAIN_SEED,
                                   lambda: dagger_with(defs, TILT_DAGGER, TRAIN_SEED))
    what = "DAgger's last learner in the tilt setting, trained on the data of your dagger_iteration,"
    record_property("measured", describe_episodes(result, what))
    record_property("figure", flight_figure(result, DAGGER_TILT_MIN_MEAN, "DAgger's last learner (tilt)",
                                            BalancingExpert(0)))
    assert result.mean >= DAGGER_TILT_MIN_MEAN, (
        f"{what} flew {result.summary()} with the tilting bird; it should reach {DAGGER_TILT_MIN_MEAN:g} "
        f"(final training loss {sum(losses[-50:]) / 50:.5f})")
