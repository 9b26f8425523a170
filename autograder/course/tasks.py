"""The graded tasks: which nbgrader test cell, which notebook, which checks, how many points."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flappy.homework import P1_NOTEBOOK as P1
from flappy.homework import P2_NOTEBOOK as P2
from flappy.homework import P3_NOTEBOOK as P3

CHECKS_DIR = Path(__file__).resolve().parents[1] / "grading" / "checks"

# How much busier than one process per core a grading machine may be before the wall-clock
# backstop, and not the CPU limit, could end a correct submission's checks.
WALL_PER_CPU = 3
WALL_MARGIN = 60  # seconds of wall time past WALL_PER_CPU times the CPU limit: the worker's start, on a busy machine
HARNESS_MARGIN = 60  # seconds the harness process has, past its worker's wall limit, to start, end and report
# The wall-clock backstop of one student's `nbgrader autograde`, and of each notebook's kernel in it: far
# above what a correct hand-in takes on a busy machine (every notebook's kernel, and checks whose limits
# are CPU time), so that only a hand-in whose cells hang one after another meets it.
AUTOGRADE_SECONDS = 3600


@dataclass(frozen=True)
class Task:
    """One autograded task: ``grade_id`` of its nbgrader test cell, and the module of checks that grades it.

    ``cpu_seconds`` is the CPU time the student's code may use in the task's sandboxed
    worker: its functions, and what the grader runs with them there (the training, the
    policy's actions in the episodes); past it, the task scores zero with a message
    saying so. ``wall_seconds`` is the backstop.

    The checks of ``test_fm_sample`` are in ``autograder/grading/checks/fm_sample.py`` (grader
    code, run by the harness's pytest session, not a test of the kit).
    """

    grade_id: str
    notebook: str
    points: float
    cpu_seconds: int = 120
    wall_backstop: int | None = None
    flights: bool = False  # graded on episodes flown: its feedback shows the grader's figure of them

    def __post_init__(self):
        for name in ("cpu_seconds", "wall_backstop"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"Task.{name} must be a whole number of seconds, at least 1; got {value!r}")

    @property
    def wall_seconds(self) -> int:
        """Real time the student's code may take in this task: a backstop, for code that sleeps or blocks.

        The limit that decides is ``cpu_seconds``: CPU time is the same on an idle and on a
        busy grading machine, wall time is not (a check that shares its core with the kernel
        and other checks takes twice as long or more). So the wall limit leaves room for
        WALL_PER_CPU times that CPU time, and no correct submission meets it.
        """
        if self.wall_backstop is not None:
            return self.wall_backstop
        return WALL_PER_CPU * self.cpu_seconds + WALL_MARGIN

    @property
    def harness_seconds(self) -> int:
        """The wall-clock backstop of the task's harness process: its worker's, plus the harness's margin."""
        return self.wall_seconds + HARNESS_MARGIN

    @property
    def checks(self) -> Path:
        return CHECKS_DIR / f"{self.grade_id.removeprefix('test_')}.py"


TASKS = {
    task.grade_id: task
    for task in [
        Task("test_bc_policy", P1, 3),
        Task("test_bc_loss", P1, 2),
        Task("test_bc_easy", P1, 2, cpu_seconds=300, flights=True),
        Task("test_fm_interpolate", P2, 3),
        Task("test_fm_sample", P2, 4),
        Task("test_fm_loss", P2, 3),
        Task("test_fm_hard", P2, 4, cpu_seconds=600, flights=True),
        Task("test_dagger_label", P3, 3),
        Task("test_dagger_aggregate", P3, 2),
        Task("test_dagger_iteration", P3, 3),
        # The learners train in the harness (checks/dagger_reference.py): the worker runs only the rollouts.
        Task("test_dagger_hard", P3, 4, cpu_seconds=300, flights=True),
        Task("test_dagger_tilt", P3, 4, cpu_seconds=300, flights=True),
    ]
}


def tasks_of(notebook_name: str) -> list[Task]:
    """The tasks graded in a notebook called ``notebook_name``, in notebook order."""
    return [t for t in TASKS.values() if t.notebook == notebook_name]
