"""Grading of Task 1 of P1 (BCPolicy).

Its public checks come from flappy.public_checks.bc_policy; the hidden ones are here.
"""


# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.bc_policy import check_outputs_are_target_heights, check_shapes, check_three_linear_layers  # noqa: F401
