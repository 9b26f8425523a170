"""A cell that needs an unfilled blank, or a result an earlier cell did not make, says so in one plain line."""

import pytest

from flappy.blanks import UnfilledBlank, requires


def test_a_missing_result_asks_to_run_the_cells_above():
    with pytest.raises(UnfilledBlank) as raised:
        with requires("the trained bc_easy and its evaluation"):
            result_easy  # noqa: B018, F821
    assert str(raised.value) == ("this cell needs the trained bc_easy and its evaluation, which the cells above "
                                 "make: run them first, then this cell (name 'result_easy' is not defined)")


def test_an_unfilled_blank_is_named_with_what_to_do():
    def stub():
        raise NotImplementedError()

    with pytest.raises(UnfilledBlank) as raised:
        with requires("Task 1 (BCPolicy)", "Task 2 (bc_loss)", "Task 3"):
            stub()
    message = str(raised.value)
    assert message.startswith("this cell needs Task 1 (BCPolicy), Task 2 (bc_loss) and Task 3, but ")
    assert message.endswith("still raises NotImplementedError: fill it in, run its cell, then run this cell again")
