"""Grading of Task 2 of P1 (bc_loss): its public checks (flappy.public_checks.bc_loss) and the hidden ones here."""


# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.bc_loss import check_mean_squared_error, check_scalar_that_backpropagates  # noqa: F401
