"""The public checks of the code tasks: what a student runs in the notebook, and what the grader runs too.

Each task has a module here (``bc_policy``, ``bc_loss``, ``fm_interpolate``,
``fm_sample``, ``fm_loss``) whose ``CHECKS`` are functions ``check(defs)`` that raise
``AssertionError`` with a message written for the student. ``defs`` is anything with
the notebook's definitions as attributes: the student's kernel namespace here, the
notebook's answer cells loaded from its file in the grader. The grader imports these
very functions and adds hidden checks of its own, so a public check and its graded
twin can never disagree.

In a notebook's graded cell::

    from flappy.public_checks import run_checks
    run_checks("test_fm_sample", globals())
"""

from __future__ import annotations

import importlib
import os
import traceback


def points(n: float):
    """Mark a check as worth ``n`` points when the grader runs it."""

    def mark(check):
        check.points = n
        return check

    return mark


class ChecksFailed(AssertionError):
    """Raised by :func:`run_checks`; IPython shows only its message, not a traceback."""

    def _render_traceback_(self):
        return [f"ChecksFailed: {self}"]


class _Definitions:
    """A notebook namespace seen as ``defs.Name``, with a message that says which cell to run."""

    def __init__(self, namespace: dict):
        self._namespace = namespace

    def __getattr__(self, name: str):
        try:
            return self._namespace[name]
        except KeyError:
            raise NameError(f"{name} is not defined yet: run the cell that defines it first") from None


def describe_failure(error: BaseException) -> str:
    """What a student should read about a check that raised ``error``."""
    from flappy.notebook_loader import unfilled_blank

    if isinstance(error, AssertionError):
        return str(error).split("\nassert ")[0].strip() or "a check failed"
    if isinstance(error, NotImplementedError):
        return f"{unfilled_blank(error) or 'a blank'} is not filled in yet (it raises NotImplementedError)"
    where = ""
    for frame in reversed(traceback.extract_tb(error.__traceback__)):
        if " cell " in frame.filename:
            where = f" (line {frame.lineno} of {frame.filename.strip('<>')})"
            break
    return f"your code raised {type(error).__name__}: {error}{where}"


def public_checks(task: str) -> list:
    """The public checks of ``task`` (a graded cell's id such as ``"test_fm_sample"``), in order."""
    name = task.removeprefix("test_")
    try:
        module = importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError:
        raise ValueError(f"no public checks for {task!r}") from None
    return list(module.CHECKS)


def run_checks(task: str, namespace: dict) -> None:
    """Run the public checks of ``task`` on the definitions in ``namespace``; raise ``ChecksFailed`` if any fails.

    Prints one line per check. Under ``nbgrader autograde`` nothing runs here: the
    grader runs the same checks, and its hidden ones, on the notebook file.
    """
    if os.environ.get("NBGRADER_EXECUTION") == "autograde":
        print(f"{task}: graded on your notebook file by the grader")
        return
    checks = public_checks(task)
    defs = _Definitions(namespace)
    failed = []
    for check in checks:
        title = check.__name__.removeprefix("check_").replace("_", " ")
        try:
            check(defs)
        except Exception as error:  # a student's code may raise anything; each check reports its own
            message = describe_failure(error)
            failed.append(message)
            print(f"  FAILED  {title}: {message}")
        else:
            print(f"  passed  {title}")
    if failed:
        raise ChecksFailed(f"{failed[0]} [{len(failed)} of {len(checks)} public checks of {task} failed]")
    print(f"{task}: all {len(checks)} public checks passed (the grader runs these and hidden ones)")
