"""The harness's pytest plugin: the checks' session, scoring checks by points into a report.

Used only inside the grader's own process (``python -m pytest -p autograder.grading.pytest_plugin``),
which never runs a line of the student's: the ``worker`` fixture starts
:mod:`autograder.grading.worker` in the sandbox and hands it the notebook, and ``defs`` are
proxies of its definitions (:mod:`autograder.grading.worker_client`). Every check is a function
marked ``@pytest.mark.points(n)`` (or given ``points`` by
:func:`flappy.public_checks.points`); a failed check contributes its message, written
for the student, never the check's source. The scores are kept by one
:class:`Scores` object of the session and written to ``--report`` at its end.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def pytest_addoption(parser):
    parser.addoption("--notebook", help="the notebook whose graded definitions are checked")
    parser.addoption("--report", help="where to write the JSON report")
    parser.addoption("--worker-cpu-seconds", type=int, default=100,
                     help="CPU time the sandboxed worker that runs the student's code may use")
    parser.addoption("--worker-wall-seconds", type=int, default=360,
                     help="wall-clock backstop of that worker, for code that sleeps or blocks")
    parser.addoption("--worker-zygote", help="the listening socket of the notebook's worker zygote, if any")
    parser.addoption("--worker-zygote-identity", help="that zygote's sandbox process, as PID:START")


def pytest_configure(config):
    config.addinivalue_line("markers", "points(n): points this check is worth")
    if config.getoption("--notebook"):  # first: the worker starts up while this process does
        from autograder.grading.worker_client import SandboxedWorker
        from autograder.course.thresholds import GRADER_THREADS

        config.stash[_WORKER] = SandboxedWorker(config.getoption("--worker-cpu-seconds"),
                                                   config.getoption("--worker-wall-seconds"), GRADER_THREADS,
                                                   zygote=config.getoption("--worker-zygote"),
                                                   zygote_identity=config.getoption("--worker-zygote-identity"))
    import torch

    from autograder.course.thresholds import GRADER_THREADS

    torch.set_num_threads(GRADER_THREADS)  # the same numbers on every machine (see thresholds.py)
    config.pluginmanager.register(Scores(config.getoption("--report")), "autograder-scores")


_WORKER = pytest.StashKey()


@pytest.fixture(scope="session")
def worker(request):
    """The sandboxed worker holding the notebook's answer cells, loaded as the kernel runs them."""
    from autograder.grading.protocol import ProtocolError

    started = request.config.stash[_WORKER]
    try:
        started.load(Path(request.config.getoption("--notebook")))
    except ProtocolError as error:
        started.close()
        pytest.fail(str(error), pytrace=False)
    yield started
    started.close()


@pytest.fixture(scope="session")
def defs(worker):
    """The notebook's graded definitions, as proxies: every use is a request to the worker."""
    return worker.defs


def student_message(excinfo) -> str:
    """What a student should read about a failed check (the public checks' wording, for every check)."""
    from autograder.grading.protocol import ProtocolError
    from flappy.public_checks import describe_failure

    error = excinfo.value
    if isinstance(error, (pytest.fail.Exception, ProtocolError)):
        return str(error)
    if _out_of_memory_here(error):
        from autograder.grading.grade import HARNESS_MEMORY

        return (f"checking your code took the grader more than its {HARNESS_MEMORY // 1024**3} GiB of memory: "
                "does your code pass or return far larger tensors than the check gave it?")
    return describe_failure(error)


def _out_of_memory_here(error: BaseException) -> bool:
    """The harness's own allocation failed (the worker's errors come described by the worker)."""
    if getattr(error, "student_description", None):
        return False
    return isinstance(error, MemoryError) or (isinstance(error, RuntimeError) and "can't allocate memory" in str(error))


def is_public(item) -> bool:
    """A check the student also runs in the notebook: one of :mod:`flappy.public_checks`, not a hidden one."""
    return getattr(getattr(item, "function", None), "__module__", "").startswith("flappy.public_checks")


def check_points(item) -> float:
    """Points of a check: its ``points`` marker, or the ``points`` a public check was given."""
    marker = item.get_closest_marker("points")
    if marker:
        return float(marker.args[0])
    return float(getattr(getattr(item, "function", None), "points", 0.0))


class Scores:
    """The session's check results, in order; written as JSON to ``path`` when the session ends."""

    def __init__(self, path: str | None):
        self.path = path
        self.results: list[dict] = []

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        outcome = yield
        report = outcome.get_result()
        if report.when == "call" or (report.when == "setup" and report.failed):
            points = check_points(item)
            entry = {"check": item.name, "max_points": points, "passed": report.passed,
                     "points": points if report.passed else 0.0, "message": None, "public": is_public(item)}
            if report.failed and call.excinfo is not None:
                entry["message"] = student_message(call.excinfo)
            # What a check measured with the student's code (record_property("measured", ...)), pass or fail.
            entry["measured"] = [str(value) for name, value in report.user_properties if name == "measured"]
            # The data of a figure of what it measured (record_property("figure", {...})), drawn by whoever shows it.
            entry["figures"] = [value for name, value in report.user_properties if name == "figure"]
            self.results.append(entry)

    def pytest_sessionfinish(self, session, exitstatus):
        started = session.config.stash.get(_WORKER, None)
        if started is not None:
            started.close()  # also when no check asked for it
        if self.path:
            Path(self.path).write_text(json.dumps(self.results))
