"""The public checks of the code tasks: what a student runs in the notebook, and what the grader runs too.

Each task has a module here (``bc_policy``, ``bc_loss``, ``fm_interpolate``,
``fm_sample``, ``fm_loss``, ``dagger_label``, ``dagger_aggregate``, ``dagger_iteration``) whose ``CHECKS`` are functions ``check(defs)`` that raise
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
import linecache
import os
import traceback
import types


def points(n: float):
    """Mark a check as worth ``n`` points when the grader runs it."""

    def mark(check):
        check.points = n
        return check

    return mark


def library_object(defs, name: str, **fields):
    """The library's ``Expert``, ``Visited`` or ``DaggerConfig``, built where the code of ``defs`` runs.

    In the notebook that is here. The grader's ``defs`` stand for a notebook loaded in
    another process, and build the object there, so the student's functions get a real
    one; its class says so (a notebook can define no name that changes this).
    """
    build = getattr(type(defs), "library_object", None)
    if build is not None:
        return build(defs, name, **fields)
    from flappy.dagger import library_object as build_here

    return build_here(name, **fields)


# Validate's dialog shows a failed cell's error in a box that neither wraps nor widens, so a long line
# of it is cut off at the box's edge (about 100 characters on a laptop) and read by scrolling sideways.
SHOWN_WIDTH = 78


def wrapped(text: str, width: int = SHOWN_WIDTH) -> str:
    """``text`` broken between words into lines of at most ``width`` characters; its own lines and indents kept.

    A continuation line is indented two spaces past the line it continues; a word longer
    than ``width`` (a path, say) stays whole on a line of its own.
    """
    import textwrap

    lines = []
    for line in text.splitlines() or [""]:
        indent = line[:len(line) - len(line.lstrip())]
        lines.extend(textwrap.wrap(line, width, subsequent_indent=indent + "  ", break_long_words=False,
                                   break_on_hyphens=False) or [line])
    return "\n".join(lines)


class ChecksFailed(AssertionError):
    """Raised by :func:`run_checks`; IPython shows only its message, not a traceback, in short lines."""

    def _render_traceback_(self):
        return [wrapped(f"ChecksFailed: {self}")]


class _Definitions:
    """A notebook namespace seen as ``defs.Name``, with a message that says which cell to run."""

    def __init__(self, namespace: dict):
        self._namespace = namespace

    def __getattr__(self, name: str):
        try:
            return self._namespace[name]
        except KeyError:
            raise NameError(f"{name} is not defined yet: run the cell that defines it first") from None


def _cell_file(value) -> str | None:
    """The file IPython compiled the cell that defined ``value`` (a function or class) under, if any."""
    functions = [value] if callable(value) and hasattr(value, "__code__") else []
    if isinstance(value, type):
        for member in vars(value).values():
            member = getattr(member, "__func__", getattr(member, "fget", member))
            if hasattr(member, "__code__"):
                functions.append(member)
    for function in functions:
        filename = function.__code__.co_filename
        if linecache.getlines(filename):
            return filename
    return None


def as_the_grader_sees_it(names, namespace: dict):
    """The cells that define ``names`` in ``namespace``, run again as the grader runs them, as ``defs``.

    The grader runs a notebook's answer cells, and only those, after a prelude of the
    setup cell's imports. Here the cells are found by the definitions they made in the
    kernel (IPython keeps each cell's source), and run the same way in a fresh module,
    so code a cell needs from outside the answer cells fails here as it would there.
    ``None`` when a cell's source cannot be found (then the kernel's namespace is used).
    """
    from flappy.notebook_loader import PRELUDE, without_ipython_syntax

    module = types.ModuleType("as_graded")
    exec(compile(PRELUDE, "<prelude>", "exec"), module.__dict__)
    done = set()
    for name in names:
        if name not in namespace:
            return _Definitions(namespace)  # the check itself says what is missing
        filename = _cell_file(namespace[name])
        if filename is None:
            return None
        if filename in done:
            continue
        done.add(filename)
        source = without_ipython_syntax("".join(linecache.getlines(filename)))
        exec(compile(source, f"<the answer cell of {name}>", "exec"), module.__dict__)
    return module


def describe_failure(error: BaseException) -> str:
    """What a student should read about a check that raised ``error``."""
    from flappy.notebook_loader import unfilled_blank

    described = getattr(error, "student_description", None)
    if described:  # raised where the student's code ran, and described there, traceback and all
        return described
    if isinstance(error, AssertionError):
        return str(error).split("\nassert ")[0].strip() or "a check failed"
    if isinstance(error, NotImplementedError):
        return f"{unfilled_blank(error) or 'a blank'} is not filled in yet (it raises NotImplementedError)"
    return f"your code raised {type(error).__name__}: {error}{_where_in_a_cell(error)}"


def _where_in_a_cell(error: BaseException) -> str:
    """`` (line N of <notebook> cell <id>)`` for the deepest frame of ``error`` in a notebook cell, or ``""``.

    Cells loaded by the grader and cells run again by :func:`as_the_grader_sees_it` are
    compiled under names that say " cell ".
    """
    for frame in reversed(traceback.extract_tb(error.__traceback__)):
        if " cell " in frame.filename:
            return f" (line {frame.lineno} of {frame.filename.strip('<>')})"
    return ""


def _task_module(task: str):
    try:
        return importlib.import_module(f"{__name__}.{task.removeprefix('test_')}")
    except ModuleNotFoundError:
        raise ValueError(f"no public checks for {task!r}") from None


def public_checks(task: str) -> list:
    """The public checks of ``task`` (a graded cell's id such as ``"test_fm_sample"``), in order."""
    return list(_task_module(task).CHECKS)


def run_checks(task: str, namespace: dict) -> None:
    """Run the public checks of ``task`` on the notebook's definitions; raise ``ChecksFailed`` if any fails.

    The checks run on what the grader will see: the answer cells that define the
    task's names, run again apart from the rest of the kernel (see
    :func:`as_the_grader_sees_it`). Prints one line per check. Under ``nbgrader
    autograde`` nothing runs here: the grader runs the same checks, and its hidden
    ones, on the notebook file.
    """
    if os.environ.get("NBGRADER_EXECUTION") == "autograde":
        print(f"{task}: graded on your notebook file by the grader")
        return
    module = _task_module(task)
    checks = list(module.CHECKS)
    try:
        defs = as_the_grader_sees_it(module.NEEDS, namespace)
    except Exception as error:  # the cell itself fails when run apart: the grader would fail the same way
        raise ChecksFailed(_outside_the_answer_cells(error, namespace) or describe_failure(error)) from None
    if defs is None:
        print("  (the cells' sources were not found; checking the kernel's definitions instead)")
        defs = _Definitions(namespace)
    failed = []
    for check in checks:
        title = check.__name__.removeprefix("check_").replace("_", " ")
        try:
            check(defs)
        except Exception as error:  # a student's code may raise anything; each check reports its own
            message = _outside_the_answer_cells(error, namespace) or describe_failure(error)
            failed.append(message)
            print(f"  FAILED  {title}: {message}")
        else:
            print(f"  passed  {title}")
    if failed:
        raise ChecksFailed(f"{failed[0]} [{len(failed)} of {len(checks)} public checks of {task} failed]")
    print(f"{task}: all {len(checks)} public checks passed (the grader runs these and hidden ones)")


def _outside_the_answer_cells(error: BaseException, namespace: dict) -> str | None:
    """For a NameError of a name the kernel has but the answer cells do not define, what to do about it."""
    name = getattr(error, "name", None)
    if not isinstance(error, NameError) or name not in namespace:
        return None
    return (f"`{name}` is defined in your kernel but outside the answer cells{_where_in_a_cell(error)}: the grader "
            f"runs only the cells marked YOUR CODE HERE, so define `{name}` inside one of them")
