"""The graded tasks: which nbgrader test cell, which notebook, which checks, how many points."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flappy.homework import P1_NOTEBOOK as P1
from flappy.homework import P2_NOTEBOOK as P2

CHECKS_DIR = Path(__file__).resolve().parent / "checks"


@dataclass(frozen=True)
class Task:
    """One autograded task: ``grade_id`` of its nbgrader test cell, and the module of checks that grades it.

    The checks of ``test_fm_sample`` are in ``autograder/checks/fm_sample.py`` (grader
    code, run by the harness's pytest session, not a test of the kit).
    """

    grade_id: str
    notebook: str
    points: float
    timeout: int = 120  # seconds for the whole task, in its own process

    @property
    def checks(self) -> Path:
        return CHECKS_DIR / f"{self.grade_id.removeprefix('test_')}.py"


TASKS = {
    task.grade_id: task
    for task in [
        Task("test_bc_policy", P1, 3),
        Task("test_bc_loss", P1, 2),
        Task("test_bc_easy", P1, 2, timeout=300),
        Task("test_fm_interpolate", P2, 3),
        Task("test_fm_sample", P2, 4),
        Task("test_fm_loss", P2, 3),
        Task("test_fm_hard", P2, 4, timeout=600),
    ]
}


def tasks_of(notebook_name: str) -> list[Task]:
    """The tasks graded in a notebook called ``notebook_name``, in notebook order."""
    return [t for t in TASKS.values() if t.notebook == notebook_name]
