"""nbgrader as the class round runs it: one command in a course folder, autograde student by student.

The lowest layer of the class round: both engines of :mod:`autograder.classroom.engines`
(one machine, Dask workers) grade through these functions, so they run nbgrader the same
way and read its logs the same way.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from autograder.classroom.nbgrader_execute import RERUN_SETTINGS
from autograder.course.paths import ASSIGNMENT, tool_env
from autograder.course.tasks import AUTOGRADE_SECONDS


def nbgrader(folder: Path, *args: str, timeout: int | None = None,
             die_with_caller: bool = False) -> subprocess.CompletedProcess:
    """Run one nbgrader command in the course ``folder``.

    ``die_with_caller``: killed when the calling thread's process dies (a Dask worker
    lost mid-task must not leave its grading running beside the task's second try).
    """
    guard = ["setpriv", "--pdeathsig", "KILL", "--"] if die_with_caller and shutil.which("setpriv") else []
    return subprocess.run([*guard, sys.executable, "-m", "nbgrader", *args], cwd=folder, env=tool_env(),
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def checked(done: subprocess.CompletedProcess, what: str) -> None:
    if done.returncode != 0:
        raise RuntimeError(f"nbgrader {what} failed (exit {done.returncode}):\n{done.stderr[-3000:]}")


UNGRADED = "not graded: "  # how a note starts when the gradebook lacks this student's grades
FEEDBACK_SECONDS = 600  # the backstop of one student's `nbgrader generate_feedback`, which runs no code


def autograde_options(cell_timeout: int | None = None, rerun: str | None = None) -> list[str]:
    """nbgrader options that override ``nbgrader_config.py`` for one autograde run.

    ``cell_timeout``: ``Execute.timeout`` (seconds per cell); ``rerun``: what the kernel
    runs again, ``RestartingExecute.rerun`` (see :mod:`autograder.classroom.nbgrader_execute`).
    """
    if rerun is not None and rerun not in RERUN_SETTINGS:
        raise ValueError(f"rerun must be one of {', '.join(RERUN_SETTINGS)}; got {rerun!r}")
    return ([f"--Execute.timeout={cell_timeout}"] if cell_timeout else []) + (
        [f"--RestartingExecute.rerun={rerun}"] if rerun else [])


def autograde_student(folder: Path, student: str, db_url: str | None = None, timeout: int = AUTOGRADE_SECONDS,
                      cell_timeout: int | None = None, rerun: str | None = None,
                      die_with_caller: bool = False) -> tuple[bool, list[str], str]:
    """``nbgrader autograde --student`` in the course ``folder``: ``(graded, notes, log)``.

    ``db_url``: the gradebook (default: the course's own); ``cell_timeout`` and ``rerun``
    override ``nbgrader_config.py`` (:func:`autograde_options`); ``graded`` is False when
    nbgrader failed or ran past ``timeout`` seconds, and the first note says so.
    """
    database = ["--db", db_url] if db_url else []
    try:
        done = nbgrader(folder, "autograde", ASSIGNMENT, "--student", student, "--force", *database,
                        *autograde_options(cell_timeout, rerun), timeout=timeout, die_with_caller=die_with_caller)
    except subprocess.TimeoutExpired:
        return False, [f"{UNGRADED}autograde did not finish within {timeout} s"], ""
    return done.returncode == 0, notes_from(done), done.stdout + done.stderr


def feedback_student(folder: Path, student: str, db_url: str | None = None,
                     die_with_caller: bool = False) -> tuple[list[str], str]:
    """``nbgrader generate_feedback --student`` in the course ``folder``: ``(notes, log)``."""
    database = ["--db", db_url] if db_url else []
    done = nbgrader(folder, "generate_feedback", ASSIGNMENT, "--student", student, "--force", *database,
                    timeout=FEEDBACK_SECONDS, die_with_caller=die_with_caller)
    notes = [] if done.returncode == 0 else [f"generate_feedback failed (exit {done.returncode})"]
    return notes, done.stdout + done.stderr


def grade_student_here(folder: Path, student: str, db_url: str | None = None, feedback: bool = True,
                       timeout: int = AUTOGRADE_SECONDS, cell_timeout: int | None = None, rerun: str | None = None,
                       die_with_caller: bool = False) -> tuple[bool, list[str], str]:
    """One student's autograde and, where it graded, feedback in the course ``folder``: ``(graded, notes, log)``."""
    graded, notes, log = autograde_student(folder, student, db_url, timeout=timeout, cell_timeout=cell_timeout,
                                           rerun=rerun, die_with_caller=die_with_caller)
    if graded and feedback:
        more, feedback_log = feedback_student(folder, student, db_url, die_with_caller=die_with_caller)
        notes, log = notes + more, log + feedback_log
    return graded, notes, log


def autograde(folder: Path, students: list[str], timeout: int = AUTOGRADE_SECONDS,
              cell_timeout: int | None = None, rerun: str | None = None) -> dict[str, list[str]]:
    """``nbgrader autograde`` student by student in the course ``folder``; what went wrong for each.

    For hand-ins already in ``submitted/`` (after ``lms collect``, say); the class round
    is :func:`autograder.classroom.class_round.run_class`.
    """
    return {student: autograde_student(folder, student, timeout=timeout, cell_timeout=cell_timeout,
                                       rerun=rerun)[1] for student in students}


def notes_from(done: subprocess.CompletedProcess) -> list[str]:
    """What a person should look at in one ``nbgrader autograde`` run: its failure, its errors and timeouts."""
    notes = []
    if done.returncode != 0:
        notes.append(f"{UNGRADED}autograde exited with status {done.returncode}")
    for line in (done.stdout + done.stderr).splitlines():
        lowered = line.lower()
        if "| ERROR]" in line or ("| WARNING]" in line and ("timeout" in lowered or "kernel" in lowered
                                                         or "repaired" in lowered)):
            notes.append(line.split("]", 1)[-1].strip()[:400])
    return list(dict.fromkeys(notes))
