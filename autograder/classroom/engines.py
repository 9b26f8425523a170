"""The class round's two engines: how the students of a course folder get graded.

Both take the students whose hand-ins sit in ``submitted/STUDENT/hw1/`` of a course
folder and leave, for each, nbgrader's ``autograded/`` and ``feedback/`` files there and
the grades in the gradebook; both return a :class:`Graded` per student and never stop
at one that fails. :func:`autograder.classroom.class_round.run_class` runs either.

* :class:`OneMachine`: one student after another, ``nbgrader autograde --student`` and
  ``generate_feedback`` in the course folder itself, into any gradebook (the course's
  SQLite ``gradebook.db`` by default).
* :class:`DaskWorkers`: one Dask task per student, :func:`grade_student`. The task carries
  the student's hand-in (the files' bytes) to whichever worker runs it and grades it
  there in a private course folder of its own (the kit's ``source/`` and the course
  folder's ``nbgrader_config.py``, nothing shared on disk), into the gradebook at ``db_url``, and brings back
  the autograded notebooks, the feedback and the log; the engine writes each student's
  files into the course folder (all of a student's or none). So a worker needs the kit
  (the same commit, its ``.venv``, bubblewrap) and a connection to the database, not the
  course folder. A task lost with its worker is run again once (the scheduler's
  ``allowed-failures``); the gradebook must be one several writers may share,
  PostgreSQL (see :mod:`autograder.classroom.gradebook_db`): SQLite is refused.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from autograder.classroom.nbgrader_runner import AUTOGRADE_SECONDS, UNGRADED, grade_student_here
from autograder.course.paths import ASSIGNMENT, ROOT
from flappy.files import atomic_open

ALLOWED_FAILURES = 1  # a task whose worker died is run again once, then reported


@dataclass
class Graded:
    """What grading one student gave: whether the gradebook has the grades, and what to look at."""

    student: str
    graded: bool
    notes: list = field(default_factory=list)  # what a person should look at
    files: dict = field(default_factory=dict)  # path in the course folder -> bytes (Dask tasks only)
    log: str = ""
    seconds: float = 0.0  # wall time
    worker: str = ""


class OneMachine:
    """Grade the students one after another, in the course folder itself."""

    def grade(self, folder: Path, students: list[str], db_url: str | None = None, *, feedback: bool = True,
              cell_timeout: int | None = None, rerun: str | None = None,
              progress: bool = True) -> dict[str, Graded]:
        from flappy.progress import progress_bar

        results = {}
        with progress_bar(len(students), "students graded", enabled=progress, unit="student") as bar:
            for student in students:
                start = time.perf_counter()
                graded, notes, log = grade_student_here(folder, student, db_url, feedback, cell_timeout=cell_timeout,
                                                        rerun=rerun)
                results[student] = Graded(student, graded, notes, log=log[-20000:],
                                          seconds=time.perf_counter() - start, worker=_here())
                bar.update(1)
        return results


class DaskWorkers:
    """Grade the students in parallel, one Dask task each, on the cluster of ``client``."""

    def __init__(self, client):
        self.client = client

    def grade(self, folder: Path, students: list[str], db_url: str | None = None, *, feedback: bool = True,
              cell_timeout: int | None = None, rerun: str | None = None,
              progress: bool = True) -> dict[str, Graded]:
        from distributed import as_completed

        from flappy.progress import progress_bar

        if not (db_url or "").startswith("postgresql"):
            kind = db_url.split(":", 1)[0] if db_url else "the course's SQLite file"
            raise ValueError(f"parallel grading needs a gradebook several graders can write at once (PostgreSQL), "
                             f"not {kind}: pass --db-url postgresql://... or --postgres")
        # The course folder's own settings (a late penalty, a rerun, a timeout) travel with each task.
        config = folder / "nbgrader_config.py"
        settings = config.read_bytes() if config.is_file() else None
        futures = {self.client.submit(grade_student, student, handin_files(folder, student), db_url, cell_timeout,
                                      rerun=rerun, feedback=feedback, config=settings, key=f"grade-{student}",
                                      pure=False): student
                   for student in students}
        results: dict[str, Graded] = {}
        with progress_bar(len(futures), "students graded", enabled=progress, unit="student") as bar:
            for future in as_completed(futures):
                student = futures[future]
                try:
                    graded = future.result()
                except Exception as error:  # KilledWorker after the retry, or the task itself failed
                    kind = type(error).__name__
                    why = ("its worker died twice while grading it" if kind == "KilledWorker"
                           else f"{kind}: {str(error)[:300]}")
                    graded = Graded(student, False, [f"{UNGRADED}{why}"])
                if graded.graded:
                    _write_files(folder, graded.files)
                results[student] = graded
                bar.update(1)
                bar.set_postfix(last=student, refresh=False)
        return results


def grade_student(student: str, handin: dict[str, bytes], db_url: str, cell_timeout: int | None = None,
                  timeout: int | None = None, kit: str | None = None, rerun: str | None = None,
                  feedback: bool = True, config: bytes | None = None) -> Graded:
    """Grade one student on this machine in a private course folder, into the gradebook at ``db_url``.

    The Dask task of :class:`DaskWorkers`. ``handin``: file name -> bytes of
    ``submitted/STUDENT/hw1/`` (notebooks, timestamp); ``config``: the course's
    ``nbgrader_config.py`` (default: the kit's).
    """
    from autograder.course.upkeep import copy_course_files

    timeout = timeout or AUTOGRADE_SECONDS
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=f"grade-{student}-") as tmp:
        course = Path(tmp) / "course"
        copy_course_files(course, Path(kit) if kit else ROOT)
        if config is not None:
            (course / "nbgrader_config.py").write_bytes(config)
        submitted = course / "submitted" / student / ASSIGNMENT
        submitted.mkdir(parents=True)
        for name, data in handin.items():
            if Path(name).name != name:
                raise ValueError(f"a hand-in file name must be a plain name, got {name!r}")
            (submitted / name).write_bytes(data)
        graded, notes, log = grade_student_here(course, student, db_url, feedback, timeout=timeout,
                                                cell_timeout=cell_timeout, rerun=rerun, die_with_caller=True)
        files = {}
        if graded:
            for kind in ("autograded", "feedback"):
                folder = course / kind / student
                for path in sorted(folder.rglob("*")) if folder.is_dir() else []:
                    if path.is_file():
                        files[str(path.relative_to(course))] = path.read_bytes()
    return Graded(student, graded, notes, files, log[-20000:], time.perf_counter() - start, _here())


def _here() -> str:
    import socket

    return f"{socket.gethostname()}:{os.getpid()}"


def _write_files(folder: Path, files: dict[str, bytes]) -> None:
    """Write a student's returned files into the course folder: each atomically, under its folder only."""
    from flappy.files import atomic_open

    root = folder.resolve()
    for relative, data in files.items():
        target = (folder / relative).resolve()
        if root not in target.parents:
            raise ValueError(f"a returned file would land outside the course folder: {relative}")
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(target, "wb") as handle:
            handle.write(data)


def write_logs(folder: Path, graded: dict[str, Graded]) -> None:
    """Each student's grading log into the course folder's ``logs/STUDENT.log``, and what needs a person.

    The notes (``logs/needs_attention.json``, for the class report) add to those of earlier
    rounds, a student graded again replacing their own.
    """
    from autograder.classroom.class_report import NOTES_FILE

    (folder / "logs").mkdir(exist_ok=True)
    for student, result in graded.items():
        (folder / "logs" / f"{student}.log").write_text(result.log)
    path = folder / "logs" / NOTES_FILE
    try:
        notes = json.loads(path.read_text())
    except (OSError, ValueError):
        notes = {}
    notes.update({student: result.notes for student, result in graded.items()})
    with atomic_open(path, "w") as handle:
        json.dump(notes, handle, indent=1)


@contextmanager
def dask_workers(workers: int | None = None, scheduler: str | None = None):
    """The Dask engine of a command: a local cluster of ``workers`` processes, or the cluster at ``scheduler``."""
    from distributed import Client

    cluster = start_local_cluster(workers) if workers else None
    try:
        with Client(cluster or scheduler) as client:
            yield DaskWorkers(client)
    finally:
        if cluster is not None:
            cluster.close()


def start_local_cluster(workers: int):
    """A Dask cluster on this machine: ``workers`` processes, one thread each."""
    import dask
    from distributed import LocalCluster

    dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                     "distributed.worker.daemon": False})  # a worker's task starts nbgrader, which starts kernels
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        silence_logs=40)


def handin_files(folder: Path, student: str) -> dict[str, bytes]:
    """The bytes of ``submitted/STUDENT/hw1/`` in the course ``folder``, by file name."""
    submitted = folder / "submitted" / student / ASSIGNMENT
    return {path.name: path.read_bytes() for path in sorted(submitted.iterdir()) if path.is_file()}


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run python -m autograder.classroom --workers N")
