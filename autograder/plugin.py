"""pytest plugin of the grader: loads the notebook once, scores checks by points, writes a report.

Used only inside the grader's own process (``python -m pytest -p autograder.plugin``).
Every check is a test marked ``@pytest.mark.points(n)``; a failed check contributes
its assertion message, written for the student, never the check's source.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

_results: list[dict] = []


def pytest_addoption(parser):
    parser.addoption("--notebook", help="the notebook whose graded definitions are checked")
    parser.addoption("--report", help="where to write the JSON report")


def pytest_configure(config):
    config.addinivalue_line("markers", "points(n): points this check is worth")
    import torch

    from autograder.thresholds import GRADER_THREADS

    torch.set_num_threads(GRADER_THREADS)  # the same numbers on every machine (see thresholds.py)


@pytest.fixture(scope="session")
def defs(request):
    """The notebook's graded definitions, loaded outside the student's kernel."""
    from flappy.notebook_loader import NotebookError, load_notebook

    try:
        # As the kernel runs them: a cell that fails costs only the tasks that need its names.
        return load_notebook(request.config.getoption("--notebook"), strict=False)
    except NotebookError as error:
        pytest.fail(str(error), pytrace=False)


def student_message(excinfo) -> str:
    """What a student should read about a failed check (the public checks' wording, for every check)."""
    from flappy.public_checks import describe_failure

    if isinstance(excinfo.value, pytest.fail.Exception):
        return str(excinfo.value)
    return describe_failure(excinfo.value)


def check_points(item) -> float:
    """Points of a check: its ``points`` marker, or the ``points`` a public check was given."""
    marker = item.get_closest_marker("points")
    if marker:
        return float(marker.args[0])
    return float(getattr(getattr(item, "function", None), "points", 0.0))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.when == "call" or (report.when == "setup" and report.failed):
        points = check_points(item)
        entry = {"check": item.name, "max_points": points, "passed": report.passed,
                 "points": points if report.passed else 0.0, "message": None}
        if report.failed and call.excinfo is not None:
            entry["message"] = student_message(call.excinfo)
        _results.append(entry)


def pytest_sessionfinish(session, exitstatus):
    path = session.config.getoption("--report")
    if path:
        Path(path).write_text(json.dumps(_results))
