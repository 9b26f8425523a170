"""pytest plugin of the grader: loads the notebook once, scores checks by points, writes a report.

Used only inside the grader's own process (``python -m pytest -p autograder.plugin``).
Every check is a test marked ``@pytest.mark.points(n)``; a failed check contributes
its assertion message, written for the student, never the check's source.
"""

from __future__ import annotations

import json
import traceback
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
        return load_notebook(request.config.getoption("--notebook"))
    except NotebookError as error:
        pytest.fail(str(error), pytrace=False)


def student_message(excinfo) -> str:
    """What a student should read about a failed check."""
    error = excinfo.value
    if isinstance(error, AssertionError):
        return str(error).split("\nassert ")[0].strip() or "a check failed"
    if isinstance(error, pytest.fail.Exception):
        return str(error)
    if isinstance(error, NotImplementedError):
        from flappy.notebook_loader import unfilled_blank

        return f"{unfilled_blank(error) or 'a blank'} is not filled in yet (it raises NotImplementedError)"
    where = ""
    for frame in reversed(traceback.extract_tb(error.__traceback__)):
        if " cell " in frame.filename:
            where = f" (line {frame.lineno} of {frame.filename.strip('<>')})"
            break
    return f"your code raised {type(error).__name__}: {error}{where}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.when == "call" or (report.when == "setup" and report.failed):
        marker = item.get_closest_marker("points")
        points = float(marker.args[0]) if marker else 0.0
        entry = {"check": item.name, "max_points": points, "passed": report.passed,
                 "points": points if report.passed else 0.0, "message": None}
        if report.failed and call.excinfo is not None:
            entry["message"] = student_message(call.excinfo)
        _results.append(entry)


def pytest_sessionfinish(session, exitstatus):
    path = session.config.getoption("--report")
    if path:
        Path(path).write_text(json.dumps(_results))
