"""The course's grader: hidden checks as pytest modules, run outside the student's kernel.

In a notebook's hidden test cell::

    from autograder import check
    check("test_fm_sample")

grades that task on the notebook file beside the kernel, in a fresh process, prints
what was lost and why, and returns the points (when an instructor runs or validates
the source notebook). Under ``nbgrader autograde`` the points come from
:mod:`autograder.classroom.nbgrader_points` instead. From a shell: ``python -m autograder NOTEBOOK...``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["check"]


def check(grade_id: str, notebook: str | Path | None = None) -> float | None:
    """Grade one task of the notebook in the current folder; print the messages, return the points.

    Under ``nbgrader autograde`` it does nothing: the kit's preprocessors grade the
    notebook as handed in, beside the kernel, and write the points into this cell
    (``autograder/classroom/nbgrader_points.py``), so nothing the kernel does can change them.
    """
    import os

    if os.environ.get("NBGRADER_EXECUTION") == "autograde":
        # Before importing the grader: the sandboxed autograde kernel sees only this file of it.
        print(f"{grade_id}: graded by the grader on the notebook as handed in")
        return None

    from autograder.grading.grade import grade_task
    from autograder.course.tasks import TASKS

    task = TASKS[grade_id]
    result = grade_task(task, Path(notebook) if notebook else Path.cwd() / task.notebook)
    for message in result.messages:
        print(f"- {message}")
    print(f"{grade_id}: {result.points:g} / {result.max_points:g} points")
    return result.points
