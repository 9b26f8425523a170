"""Grading of Task 2 of P1 (bc_loss).

Its public checks come from flappy.public_checks.bc_loss; the hidden ones are here.
"""


# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.bc_loss import check_mean_squared_error, check_scalar_that_backpropagates  # noqa: F401
