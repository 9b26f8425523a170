"""P3 end to end in the tilt setting: DAgger with the student's dagger_iteration keeps the bird level.

The same loop as the hard course's (checks/dagger_hard.py), with the balancing expert, the
grader's learner reading six numbers, and ``TILT_DAGGER``. BC on that expert's own
demonstrations tips over at any amount of them, so only labels at the learner's own
states (the student's labelling, aggregation and rollouts) pass.
"""

import pytest

from autograder.course.thresholds import DAGGER_TILT_MIN_MEAN
from autograder.grading.checks.dagger_hard import graded_dagger


@pytest.mark.points(4)
def check_dagger_keeps_the_tilting_bird_level(defs, pytestconfig, record_property):
    from flappy import BalancingExpert
    from flappy.recipes import TILT_DAGGER

    graded_dagger(defs, pytestconfig, record_property, "dagger_tilt", TILT_DAGGER, DAGGER_TILT_MIN_MEAN,
                  "DAgger's last learner in the tilt setting, trained on the data of your dagger_iteration,",
                  "DAgger's last learner (tilt)", BalancingExpert(0), "with the tilting bird")
