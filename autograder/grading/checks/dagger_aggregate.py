"""Grading of Task 2 of P3 (aggregate).

Its public checks come from flappy.public_checks.dagger_aggregate; the hidden ones are here.
"""

import numpy as np
import pytest

# The public checks, graded here with the very code the student ran in the notebook.
from flappy.public_checks.dagger_aggregate import (  # noqa: F401
    aggregated,
    aggregation_problem,
    check_keeps_the_earlier_data_and_adds_the_new,
    data,
)


@pytest.mark.points(1)
def check_any_sizes_in_float32(defs):
    for n_old, n_new in ((1, 700), (500, 1), (3, 3)):
        earlier, added = data(n_old, n_old), data(n_new, 100 + n_new)
        out_states, out_actions = aggregated(defs, earlier, added)
        why = aggregation_problem(out_states, out_actions, earlier, added)
        if why:
            raise AssertionError(f"with {n_old} earlier and {n_new} new pairs: {why}")
        assert out_states.dtype == np.float32 and out_actions.dtype == np.float32, (
            f"aggregate returned dtypes {out_states.dtype} and {out_actions.dtype}; keep float32, as the data came")
