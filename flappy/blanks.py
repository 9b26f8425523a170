"""Friendly failure for notebook cells that need a blank the student has not filled in yet.

    with requires("Task 1 (BCPolicy)", "Task 2 (bc_loss)"):
        policy = BCPolicy()
        ...

A ``NotImplementedError`` from a stub, or a ``NameError`` for a result an earlier
cell could not make, becomes one short line in the notebook instead of a long
traceback from inside the library.
"""

from __future__ import annotations

from contextlib import contextmanager


class UnfilledBlank(RuntimeError):
    """Raised by :func:`requires`; IPython shows only its message."""

    def _render_traceback_(self):
        return [f"UnfilledBlank: {self}"]


def _listed(items) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


@contextmanager
def requires(*tasks: str):
    """Turn a stub's NotImplementedError (or a missing earlier result) into a one-line message."""
    from flappy.notebook_loader import unfilled_blank

    try:
        yield
    except NotImplementedError as error:
        where = unfilled_blank(error)
        blank = f"{where} still raises NotImplementedError" if where else "a blank still raises NotImplementedError"
        raise UnfilledBlank(f"this cell needs {_listed(tasks)}, but {blank}: fill it in, run its cell, "
                            "then run this cell again") from None
    except NameError as error:
        raise UnfilledBlank(f"this cell needs {_listed(tasks)}, which the cells above make: run them first, "
                            f"then this cell ({error})") from None
