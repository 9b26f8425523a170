"""Grade a notebook task by task, each task in a harness process of its own.

Nothing the student's kernel did (monkeypatching, deleted cells, blanked files) can
reach these processes, and no student code runs in them: each harness (pytest with
:mod:`autograder.plugin`) starts a sandboxed worker that loads the notebook's answer
cells from the file's text (:mod:`autograder.harness`), runs the task's checks
against it, and writes the report that this module reads.

Grading refuses to start where the sandbox cannot run, unless the instructor set
``AUTOGRADER_UNSANDBOXED=1``; then every task's messages say so.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from autograder import sandbox
from autograder.repo import tool_env
from autograder.tasks import CHECKS_DIR, TASKS, Task, tasks_of
from autograder.thresholds import GRADER_THREADS


@dataclass
class TaskResult:
    """Points of one task and the messages that explain what was lost."""

    grade_id: str
    points: float
    max_points: float
    messages: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"points": self.points, "max_points": self.max_points, "messages": self.messages}


def _grader_env() -> dict:
    threads = str(GRADER_THREADS)
    return tool_env(PYTHONWARNINGS="ignore", OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads)


def grade_task(task: Task, notebook: Path) -> TaskResult:
    """Run the checks of ``task`` on ``notebook`` in a fresh process; never raises for bad student code."""
    require_sandbox()
    notebook = Path(notebook).resolve()
    with tempfile.TemporaryDirectory(prefix="grade-") as tmp:
        report = Path(tmp) / "report.json"
        command = [
            sys.executable, "-m", "pytest", str(task.checks), "-q", "--assert=plain", "--no-header",
            "-p", "no:cacheprovider", "-p", "autograder.plugin", "--rootdir", str(CHECKS_DIR),
            "-c", str(CHECKS_DIR / "pytest.ini"), f"--notebook={notebook}", f"--report={report}",
            f"--worker-cpu-seconds={task.cpu_seconds}", f"--worker-wall-seconds={task.wall_seconds}",
        ]
        try:
            done = subprocess.run(command, cwd=tmp, env=_grader_env(), capture_output=True, text=True,
                                  timeout=task.harness_seconds, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            return TaskResult(task.grade_id, 0.0, task.points,
                              [f"the checks did not finish within {task.harness_seconds} s: "
                               "does your code wait for something that never comes?"])
        if not report.exists():
            tail = (done.stdout + done.stderr).strip().splitlines()[-3:]
            return TaskResult(task.grade_id, 0.0, task.points,
                              ["the grader could not run your code (its process ended early: "
                               f"exit status {done.returncode}). Last lines: " + " | ".join(tail)])
        checks = json.loads(report.read_text())
    points = round(sum(c["points"] for c in checks), 6)
    messages = list(dict.fromkeys([c["message"] for c in checks if c["message"]] +
                                  [line for c in checks for line in c.get("measured", [])]))
    if not checks:
        messages.append("no check could run")
    if sandbox.unsandboxed():
        messages.append(sandbox.UNSANDBOXED_NOTE)
    return TaskResult(task.grade_id, min(points, task.points), task.points, messages)


def require_sandbox() -> None:
    """Raise :class:`sandbox.SandboxUnavailable` (one line: the fix) unless grading may start."""
    if sandbox.unsandboxed():
        return
    try:
        sandbox.check_available()
    except sandbox.SandboxUnavailable as problem:
        raise sandbox.SandboxUnavailable(
            f"grading needs the sandbox: {problem} (or set {sandbox.UNSANDBOXED}=1 to grade without it, "
            "which every grade will then say)") from None


def grade_notebook(notebook: Path, only: list[str] | None = None) -> dict[str, TaskResult]:
    """Every task of the notebook (found by its file name), or just the ``only`` ones."""
    tasks = [t for t in tasks_of(Path(notebook).name) if not only or t.grade_id in only]
    if not tasks:
        known = sorted({t.notebook for t in TASKS.values()})
        raise ValueError(f"{Path(notebook).name} is not a graded notebook of this course: expected one of {known}")
    return {task.grade_id: grade_task(task, notebook) for task in tasks}
