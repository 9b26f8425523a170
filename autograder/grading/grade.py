"""Grade a notebook task by task, each task in a harness process of its own.

Nothing the student's kernel did (monkeypatching, deleted cells, blanked files) can
reach these processes, and no student code runs in them: each harness (pytest with
:mod:`autograder.grading.pytest_plugin`) starts a sandboxed worker that loads the notebook's answer
cells from the file's text (:mod:`autograder.grading.worker_client`), runs the task's checks
against it, and writes the report that this module reads.

Grading refuses to start where the sandbox cannot run, unless the instructor set
``AUTOGRADER_UNSANDBOXED=1``; then every task's messages say so. A hand-in that cannot
be graded at all (no such file, not a notebook, a notebook of another course) is refused
with one line, :class:`HandInError`, before any process starts. Each harness runs under
limits of its own (:data:`HARNESS_MEMORY`, :func:`harness_cpu_seconds`): a task whose
checks exceed them scores zero, and the other tasks are graded as usual.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

from autograder.grading import sandbox
from autograder.grading.course_cells import course_answer_cells
from autograder.grading.harness_forkserver import run_harness
from autograder.grading.repair import Unrecognised, release_notebook, repair, which_notebook
from autograder.course.paths import tool_env
from autograder.course.tasks import CHECKS_DIR, TASKS, Task, tasks_of
from autograder.course.thresholds import GRADER_THREADS
from flappy.notebook_loader import NotebookError, answer_cells, read_notebook

# Address space of a harness process: torch, pytest, the checks and the environment map about
# 1 GB; the checks of a correct hand-in never come near this. The hard limit stays as it was, so
# that the worker's sandbox can give the worker its own, larger one.
HARNESS_MEMORY = 3 * 1024**3
HARNESS_CPU_MARGIN = 120  # CPU seconds a harness may use past its worker's: start-up, the episodes, the demos
HARNESS_CPU_STATUSES = (-signal.SIGXCPU, -signal.SIGKILL)
# The tasks whose checks send tensors of the meta device (a student's code must follow its input's
# device): their harness server warms that device once (harness_forkserver.WARM_UPS).
META_DEVICE_TASKS = frozenset({"test_fm_interpolate", "test_fm_sample"})
ZYGOTE_MARGIN_SECONDS = 60  # of CPU and, per task, of wall time, for a notebook's worker zygote beside its tasks'


class HandInError(ValueError):
    """A hand-in that cannot be graded at all; the message (one line) names the file and what to do."""


def harness_cpu_seconds(task: Task) -> int:
    """CPU time of a task's harness process: what its own checks need, beside its worker's limit."""
    return task.cpu_seconds + HARNESS_CPU_MARGIN


def _another_notebook(shown: Path, name: str) -> HandInError:
    expected = course_answer_cells(name)
    return HandInError(f"{shown} has none of the answer cells of this course's {name} ({', '.join(expected)}): it is "
                       f"another notebook; hand in the course's {name} with your answers in its answer cells")


@dataclass
class HandIn:
    """A hand-in ready to grade: a repaired copy named as the course's notebook, and what was repaired."""

    shown_as: Path  # the student's file
    path: Path  # the copy the checks read, named as the course notebook it is graded as
    repairs: list = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.path.name


def _not_of_this_course(notebook: Path) -> ValueError:
    known = sorted({t.notebook for t in TASKS.values()})
    return ValueError(f"{notebook.name} is not a graded notebook of this course: expected one of {known}")


@contextmanager
def prepared_hand_in(notebook: Path) -> Iterator[HandIn]:
    """The hand-in at ``notebook``, recognised and repaired (:mod:`autograder.grading.repair`) as nbgrader's first step does.

    A file under another name is recognised by its content. Raises :class:`HandInError`
    (one line) for a hand-in that cannot be graded at all, and ``ValueError`` for a file
    that is none of the course's notebooks, before any process starts.
    """
    notebook = Path(notebook)
    if not notebook.exists():
        raise HandInError(f"no notebook at {notebook}: check the path of the hand-in")
    named = bool(tasks_of(notebook.name))
    try:
        handed_in = read_notebook(notebook)
    except NotebookError as problem:
        if not named:
            raise _not_of_this_course(notebook) from None
        raise HandInError(str(problem)) from None
    name = notebook.name if named else which_notebook(handed_in)
    if name is None:
        raise _not_of_this_course(notebook)
    repairs = [] if named else [f"'{notebook.name}' was graded as {name}, which its content is"]
    try:
        repaired = repair(handed_in, release_notebook(name))
    except Unrecognised:
        raise _another_notebook(notebook, name) from None
    except Exception as problem:  # JSON that nbformat cannot take as a notebook
        raise HandInError(f"{notebook} is not a notebook Jupyter can open ({type(problem).__name__}): open it in "
                          "Jupyter to check, or start again from the released notebook and copy your answers in") \
            from None
    if not {grade_id for grade_id, _ in answer_cells(repaired.notebook)} & set(course_answer_cells(name)):
        raise _another_notebook(notebook, name)
    with tempfile.TemporaryDirectory(prefix="hand-in-") as tmp:
        path = Path(tmp) / name
        nbformat.write(repaired.notebook, str(path))
        yield HandIn(notebook, path, repairs + repaired.repairs)


def _limit_the_harness(pid: int, cpu_seconds: int) -> None:
    """Memory and CPU limits of a harness process, set from outside it (no code runs in the child first)."""
    try:
        _, hard = resource.prlimit(pid, resource.RLIMIT_AS)
        soft = HARNESS_MEMORY if hard == resource.RLIM_INFINITY else min(HARNESS_MEMORY, hard)
        resource.prlimit(pid, resource.RLIMIT_AS, (soft, hard))
        resource.prlimit(pid, resource.RLIMIT_CPU, (cpu_seconds, cpu_seconds + 5))
        resource.prlimit(pid, resource.RLIMIT_CORE, (0, 0))  # a harness at its limit leaves no gigabyte behind
    except ProcessLookupError:
        pass  # it ended already: its report, or its absence, says how


@dataclass
class TaskResult:
    """Points of one task and the messages that explain what was lost.

    ``checks`` is the harness's report, one entry per check (``check``, ``points``,
    ``max_points``, ``message``, ``measured``, and ``public``: whether the student also
    runs it in the notebook), for a caller that shows public and hidden checks apart.
    """

    grade_id: str
    points: float
    max_points: float
    messages: list = field(default_factory=list)
    checks: list = field(default_factory=list)

    @property
    def figures(self) -> list[dict]:
        """The data of the figures the checks drew of what they measured (autograder.grading.measurements)."""
        return [figure for c in self.checks for figure in c.get("figures", [])]

    def as_dict(self) -> dict:
        return {"points": self.points, "max_points": self.max_points, "messages": self.messages,
                "figures": self.figures}


def _grader_env() -> dict:
    # PYTEST_DISABLE_PLUGIN_AUTOLOAD: a harness loads its one plugin by name (-p), not every pytest plugin
    # installed on the grading machine; loading those (xdist, timeout, anyio...) cost 1 s of each task.
    threads = str(GRADER_THREADS)
    return tool_env(PYTHONWARNINGS="ignore", OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads,
                    PYTEST_DISABLE_PLUGIN_AUTOLOAD="1")


def grade_task(task: Task, notebook: Path) -> TaskResult:
    """Run the checks of ``task`` on ``notebook`` in a fresh process; never raises for bad student code.

    Raises :class:`HandInError` for a hand-in that cannot be graded at all.
    """
    require_sandbox()
    with prepared_hand_in(notebook) as hand_in:
        return _run_checks(task, hand_in.path)


class NotebookZygote:
    """The worker zygote of one hand-in notebook's ``tasks`` (:mod:`autograder.grading.zygote`); close it.

    Started when a first harness needs a worker, so that a notebook whose reports are all
    known starts none; a caller that grades the tasks one call of :func:`grade_hand_in` at
    a time passes it to each.
    """

    def __init__(self, tasks: list[Task]):
        self.tasks = tasks
        self.zygote = None
        # One task gains nothing from a zygote. Only a grader running as root gets one: there its sandbox is
        # two user namespaces deep, so no process above the zygote can be traced by the student's code, and the
        # scratch folder is the only place it may write. Without root the bwrap process above it could be.
        self.tried = len(tasks) < 2 or sandbox.unsandboxed() or os.geteuid() != 0

    def arguments(self, task: Task) -> list[str]:
        """The harness's arguments that name the zygote for ``task``; none where there is none, it has ended, or
        too little of its time is left for the task."""
        from autograder.grading.workers import WorkerZygote

        if not self.tried:
            self.tried = True
            # Each worker takes its own task's CPU limit, below this; the margins are the zygote's own use.
            cpu_seconds = max(task.cpu_seconds for task in self.tasks) + ZYGOTE_MARGIN_SECONDS
            wall_seconds = sum(task.harness_seconds + ZYGOTE_MARGIN_SECONDS for task in self.tasks)
            try:
                self.zygote = WorkerZygote(cpu_seconds, wall_seconds, GRADER_THREADS)
                self.ends = time.monotonic() + wall_seconds
            except (OSError, ValueError):
                pass  # e.g. a socket path too long for this TMPDIR: each task starts its worker afresh
        if self.zygote is None or self.zygote.process.poll() is not None:
            return []
        if time.monotonic() + task.harness_seconds + ZYGOTE_MARGIN_SECONDS > self.ends:
            return []
        return [f"--worker-zygote={self.zygote.path}", f"--worker-zygote-identity={self.zygote.identity}"]

    def close(self) -> None:
        if self.zygote is not None:
            self.zygote.close()


def _run_checks(task: Task, notebook: Path, zygote: NotebookZygote | None = None) -> TaskResult:
    from autograder.grading.training_cache import report_once

    ended = []  # why the harness left no report

    def check() -> list | None:
        with tempfile.TemporaryDirectory(prefix="grade-") as tmp:
            report = Path(tmp) / "report.json"
            args = [
                str(task.checks), "-q", "--assert=plain", "--no-header",
                "-p", "no:cacheprovider", "-p", "autograder.grading.pytest_plugin", "--rootdir", str(CHECKS_DIR),
                "-c", str(CHECKS_DIR / "pytest.ini"), f"--notebook={notebook}", f"--report={report}",
                f"--worker-cpu-seconds={task.cpu_seconds}", f"--worker-wall-seconds={task.wall_seconds}",
            ]
            if zygote:
                args += zygote.arguments(task)
            harness = run_harness(args, _grader_env(), tmp, lambda pid: _limit_the_harness(pid, harness_cpu_seconds(task)),
                                  task.harness_seconds, warm=("meta",) if task.grade_id in META_DEVICE_TASKS else ())
            if harness.status is None:
                ended.append(f"the checks did not finish within {task.harness_seconds} s: "
                             "does your code wait for something that never comes?")
                return None
            if not report.exists():
                ended.append(_why_the_harness_ended(task, harness.status, harness.output))
                return None
            return json.loads(report.read_text())

    checks = report_once(notebook, task, check)
    if checks is None:
        return TaskResult(task.grade_id, 0.0, task.points, ended)
    points = round(sum(c["points"] for c in checks), 6)
    messages = list(dict.fromkeys([c["message"] for c in checks if c["message"]] +
                                  [line for c in checks for line in c.get("measured", [])]))
    if not checks:
        messages.append("no check could run")
    if sandbox.unsandboxed():
        messages.append(sandbox.unsandboxed_note())
    return TaskResult(task.grade_id, min(points, task.points), task.points, messages, checks)


def _why_the_harness_ended(task: Task, status: int, output: str) -> str:
    """What to tell the student when a harness ended without its report."""
    if status in HARNESS_CPU_STATUSES:
        return (f"checking your code took the grader more than its {harness_cpu_seconds(task)} s of CPU time for this "
                "task, so the task scores zero: does your code call the objects it was given far more often than "
                "the task needs?")
    if "MemoryError" in output or "can't allocate memory" in output:
        return (f"checking your code took the grader more than its {HARNESS_MEMORY // 1024**3} GiB of memory for "
                "this task, so the task scores zero: does your code pass or return far larger tensors than the "
                "check gave it?")
    tail = output.strip().splitlines()[-3:]
    return f"the grader could not run your code (its process ended early: exit status {status}). Last lines: " + \
        " | ".join(tail)


def require_sandbox() -> None:
    """Raise :class:`sandbox.SandboxUnavailable` (one line: the fix) unless grading may start."""
    if sandbox.separate_user():
        from autograder.grading import separate_user

        separate_user.check_available()
        return
    if sandbox.unsandboxed():
        return
    try:
        sandbox.check_available()
    except sandbox.SandboxUnavailable as problem:
        raise sandbox.SandboxUnavailable(
            f"grading needs the sandbox: {problem} (or set {sandbox.UNSANDBOXED}=1 to grade without it, "
            "which every grade will then say)") from None


def grade_notebook(notebook: Path, only: list[str] | None = None) -> dict[str, TaskResult]:
    """Every task of the notebook, or just the ``only`` ones; see :func:`grade_hand_in`."""
    return grade_hand_in(notebook, only)[1]


def grade_hand_in(notebook: Path, only: list[str] | None = None,
                  zygote: NotebookZygote | None = None) -> tuple[HandIn, dict[str, TaskResult]]:
    """``(hand-in, {grade_id: TaskResult})``: every task of the notebook, or just the ``only`` ones.

    The notebook is recognised and repaired first (:func:`prepared_hand_in`), which raises
    :class:`HandInError` (a ``ValueError``) before any task starts when the hand-in cannot
    be graded at all, ``ValueError`` for a file that is none of the course's notebooks.
    The tasks' workers are forked from ``zygote`` (the caller's, which it closes), else from
    one made for these tasks.
    """
    with prepared_hand_in(notebook) as hand_in:
        tasks = [t for t in tasks_of(hand_in.name) if not only or t.grade_id in only]
        if not tasks:
            raise _not_of_this_course(Path(notebook))
        require_sandbox()
        own = zygote is None
        zygote = NotebookZygote(tasks) if own else zygote
        try:
            return hand_in, {task.grade_id: _run_checks(task, hand_in.path.resolve(), zygote) for task in tasks}
        finally:
            if own:
                zygote.close()
