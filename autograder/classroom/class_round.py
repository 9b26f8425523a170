"""Run nbgrader end to end on a class: generate, collect, autograde, feedback, export, report.

    python -m autograder.classroom [--folder demo_class] [--students ada,bo,cy,di]
    python -m autograder.classroom --workers 2 --postgres          # in parallel, on this machine
    python -m autograder.classroom --scheduler tcp://HOST:8786 --db-url postgresql://...

builds a course folder beside nothing of the instructor's (a copy of
``nbgrader_config.py`` and ``source/``), hands in the demo students' notebooks,
runs ``nbgrader autograde`` (one student at a time, so one bad submission cannot
stop the others), ``generate_feedback`` and ``export``, and prints the grade table
and the submissions that need a person's attention.

With ``--workers N`` or ``--scheduler ADDRESS`` the students are graded in parallel
on Dask distributed (:mod:`autograder.classroom.engines`), into a PostgreSQL gradebook
(``--db-url``, or ``--postgres`` for a private server for this run); without
them, one after another into the course's SQLite ``gradebook.db``.

Exit status 0 when nbgrader graded every hand-in (notes such as a restarted kernel
or a missing notebook are printed, not failures); 3 when some hand-in could not be
graded at all, so the gradebook lacks its grades; 4 when the gradebook's database
could not be reached.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from autograder.classroom.class_report import read_grades as export_grades  # noqa: F401  (callers' name)
from autograder.classroom.class_report import write_class_report
from autograder.course.bugs import ALL
from autograder.course.upkeep import make_course_folder
from autograder.classroom.nbgrader_execute import RERUN_SETTINGS
from autograder.classroom.nbgrader_runner import (  # noqa: F401  (the class round's tools, used here and by callers)
    AUTOGRADE_SECONDS,
    UNGRADED,
    autograde,
    autograde_options,
    checked,
    nbgrader,
    notes_from,
)
from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, RELEASE_DIR, ROOT, SOURCE_DIR
from autograder.course.paths import P1_NOTEBOOK as P1
from autograder.course.paths import P2_NOTEBOOK as P2
from autograder.course.paths import P3_NOTEBOOK as P3
from autograder.course.tasks import TASKS

# Demo students: which notebook each hands in (a catalogue entry, the reference, or the blank release).
DEMO_STUDENTS = {
    "ada": {P1: "reference", P2: "reference", P3: "reference"},
    "bo": {P1: "bc_sum_loss", P2: "rand_vs_randn_tau", P3: "labels_from_the_learner"},
    "cy": {P1: "release", P2: "release", P3: "release"},
    "di": {P1: "no_sigmoid"},  # P2 and P3 never handed in
}


@dataclass
class StudentReport:
    name: str
    scores: dict = field(default_factory=dict)  # grade_id -> points
    attention: list = field(default_factory=list)  # what a person should look at
    written: dict = field(default_factory=dict)  # a written answer's grade_id -> points given by hand (None: not yet)


def make_course(folder: Path, db_url: str | None = None) -> None:
    """A fresh course folder with the assignment generated and in its gradebook (``db_url``, or its SQLite file)."""
    if folder.exists():
        shutil.rmtree(folder)
    make_course_folder(folder, db_url=db_url)


def add_students(folder: Path, students: list[str], db_url: str | None = None) -> None:
    """Add ``students`` to the course's gradebook (``db_url``, or its SQLite file), in one nbgrader command."""
    if not students:
        return
    database = ["--db", db_url] if db_url else []
    with tempfile.TemporaryDirectory(prefix="students-") as tmp:
        listing = Path(tmp) / "students.csv"
        with open(listing, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["id"])
            writer.writerows([student] for student in students)
        checked(nbgrader(folder, "db", "student", "import", str(listing), *database), "db student import")


def hand_in(folder: Path, student: str, notebooks: dict[str, Path]) -> list[str]:
    """Put a student's notebooks where nbgrader collects them (:func:`add_students` adds the student).

    ``notebooks``: course notebook name -> the file handed in. A file whose own name is
    none of the course's (``p1_behaviour_cloning (1).ipynb``) is recognised by its
    content; what was renamed is returned, a line each.
    """
    target = folder / "submitted" / student / ASSIGNMENT
    target.mkdir(parents=True, exist_ok=True)
    notes = []
    for name, path in notebooks.items():
        name, note = _course_name(Path(path), name)
        if note:
            notes.append(note)
        shutil.copy(path, target / name)
    (target / "timestamp.txt").write_text("2026-12-01 12:00:00.000000 UTC")
    return notes


def _course_name(path: Path, name: str) -> tuple[str, str | None]:
    """The course notebook name a hand-in is graded under, and a line saying so where its own name differs."""
    if path.name in NOTEBOOKS:
        return path.name, None
    from autograder.grading.repair import which_notebook

    try:
        found = which_notebook(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError):
        found = None
    found = found or name
    return found, f"'{path.name}' was handed in; by its content it is {found}, and graded as that"


def demo_notebook(kind: str, name: str, scratch: Path) -> Path:
    if kind == "reference":
        return SOURCE_DIR / name
    if kind == "release":
        return RELEASE_DIR / name
    submission = ALL[kind]
    if submission.notebook != name:
        raise ValueError(f"catalogue entry {kind} is a {submission.notebook} submission, not {name}")
    return submission.write(scratch / kind)


def run_class(folder: Path, students: dict[str, dict[str, str]], engine=None, db_url: str | None = None,
              feedback: bool = True, cell_timeout: int | None = None, rerun: str | None = None,
              progress: bool = True) -> list[StudentReport]:
    """The whole round: course, hand-ins, autograde and feedback, export. Returns a report per student.

    ``students``: name -> {course notebook: what is handed in (see :func:`demo_notebook`)}.
    ``engine``: :class:`~autograder.classroom.engines.OneMachine` (default) or
    :class:`~autograder.classroom.engines.DaskWorkers`; ``db_url``: the gradebook
    (default: the course's SQLite file), which parallel grading needs on PostgreSQL.
    The grades are exported to the course folder's ``grades.csv``, and each student's
    grading log to ``logs/STUDENT.log``.
    """
    from autograder.classroom.engines import OneMachine, write_logs

    engine = engine or OneMachine()
    folder = folder.resolve()
    with _gradebook(db_url):
        make_course(folder, db_url)
    scratch = folder / "scratch"
    attention = {}
    for student, kinds in students.items():
        attention[student] = hand_in(folder, student, {name: demo_notebook(kind, name, scratch)
                                                       for name, kind in kinds.items()})
    add_students(folder, list(students), db_url)
    graded = engine.grade(folder, list(students), db_url, feedback=feedback, cell_timeout=cell_timeout,
                          rerun=rerun, progress=progress)
    for student, result in graded.items():
        attention[student] += result.notes
    write_logs(folder, graded)
    database = ["--db", db_url] if db_url else []
    exported = nbgrader(folder, "export", *database, "--to", str(folder / "grades.csv"))
    with _gradebook(db_url):
        grades = export_grades(folder, db_url, only=list(students), written=True)
    reports = []
    for student in students:
        mine = grades.get(student, {})
        report = StudentReport(student, {g: v for g, v in mine.items() if g in TASKS}, attention[student],
                               {g: v for g, v in mine.items() if g not in TASKS})
        report.attention += [f"{name} was not handed in" for name in NOTEBOOKS if name not in students[student]]
        reports.append(report)
    if exported.returncode != 0:
        reports[0].attention.append("nbgrader export failed: " + exported.stderr[-200:])
    with _gradebook(db_url):
        write_class_report(folder, db_url, {r.name: r.attention for r in reports})
    return reports


class GradebookUnreachable(RuntimeError):
    """The gradebook's database server could not be reached; the message says what to do."""


@contextmanager
def _gradebook(db_url: str | None):
    """Where the gradebook is a server's (``db_url``), its failure becomes :class:`GradebookUnreachable`."""
    try:
        yield
    except Exception as error:
        if db_url is None or isinstance(error, GradebookUnreachable):
            raise
        text = str(error).strip().splitlines()
        raise GradebookUnreachable(
            f"the gradebook at {db_url} could not be used ({text[-1][:300] if text else type(error).__name__}): "
            "start its server and run the same command again; it grades the whole class again, and a student's "
            "grades and files are written whole or not at all") from None


def print_table(reports: list[StudentReport]) -> None:
    """The grade table: each task's points per student, the written answers' (— until graded by hand), the totals."""
    from autograder.classroom.class_report import written_answers

    maxima = {g: t.points for g, t in TASKS.items()} | {g: p for g, (_, p) in written_answers().items()}
    width = max(len(i) for i in [*maxima, "total (autograded + written)"])
    print(f"{'task':{width}s} " + " ".join(f"{r.name:>6s}" for r in reports) + "   max")
    for grade_id, most in maxima.items():
        cells = []
        for report in reports:
            value = report.scores.get(grade_id, report.written.get(grade_id))
            cells.append(f"{'—' if value is None else f'{value:g}':>6s}")
        print(f"{grade_id:{width}s} " + " ".join(cells) + f"   {most:g}")
    totals = [sum(v for v in r.scores.values() if v is not None) for r in reports]
    print(f"{'total (autograded)':{width}s} " + " ".join(f"{t:6g}" for t in totals)
          + f"   {sum(t.points for t in TASKS.values()):g}")
    totals = [t + sum(v for v in r.written.values() if v is not None) for t, r in zip(totals, reports)]
    print(f"{'total (autograded + written)':{width}s} " + " ".join(f"{t:6g}" for t in totals)
          + f"   {sum(maxima.values()):g}")
    for report in reports:
        for note in report.attention:
            print(f"needs attention: {report.name}: {note}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m autograder.classroom", description=__doc__.splitlines()[0])
    parser.add_argument("--folder", type=Path, default=ROOT / "demo_class")
    parser.add_argument("--students", default=",".join(DEMO_STUDENTS), help="comma-separated demo students")
    parser.add_argument("--json", action="store_true", help="end with the grades as one line of JSON")
    parser.add_argument("--cell-timeout", type=int, default=None,
                        help="seconds a notebook cell may run (default: Execute.timeout of nbgrader_config.py)")
    parser.add_argument("--rerun", choices=RERUN_SETTINGS, default=None,
                        help="what the kernel runs again (default: RestartingExecute.rerun of nbgrader_config.py)")
    engine = parser.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, help="grade in parallel on a local Dask cluster of N workers")
    engine.add_argument("--scheduler", help="grade in parallel on the Dask cluster at this address")
    database = parser.add_mutually_exclusive_group()
    database.add_argument("--db-url", help="the gradebook's database (parallel grading: postgresql://...)")
    database.add_argument("--postgres", action="store_true",
                          help="a private PostgreSQL server for this run's gradebook (for a demo: the grades are "
                               "exported to the course folder's grades.csv, and the server's data is removed)")
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        parser.error("--workers must be at least 1")
    parallel = args.workers is not None or args.scheduler is not None
    if parallel and not (args.db_url or args.postgres):
        parser.error("parallel grading needs a gradebook several graders can write at once: "
                     "pass --db-url postgresql://... or --postgres")
    unknown = [name for name in args.students.split(",") if name and name not in DEMO_STUDENTS]
    if unknown:
        parser.error(f"unknown demo student(s) {', '.join(unknown)}: choose from {', '.join(DEMO_STUDENTS)}")
    chosen = {name: DEMO_STUDENTS[name] for name in args.students.split(",") if name}
    if parallel:
        try:
            reports = _run_parallel(args, chosen)
        except GradebookUnreachable as error:
            print(f"error: {error}", file=sys.stderr)
            return 4
    else:
        reports = run_class(args.folder, chosen, cell_timeout=args.cell_timeout, rerun=args.rerun)
    print_table(reports)
    if args.json:
        print(json.dumps({r.name: {"scores": r.scores, "attention": r.attention} for r in reports}))
    ungraded = [r.name for r in reports if any(note.startswith(UNGRADED) for note in r.attention)]
    if ungraded:
        print(f"nbgrader could not grade every submission of: {', '.join(ungraded)}", file=sys.stderr)
        return 3
    return 0


def _run_parallel(args, chosen: dict) -> list[StudentReport]:
    from autograder.classroom.engines import dask_workers
    from autograder.classroom.gradebook_db import PostgresServer

    server = PostgresServer().start() if args.postgres else None
    try:
        # A private server goes at the end: its grades stay, in the course folder's grades.csv.
        with dask_workers(args.workers, args.scheduler) as engine:
            return run_class(args.folder, chosen, engine, server.url if server else args.db_url,
                             cell_timeout=args.cell_timeout, rerun=args.rerun)
    finally:
        if server is not None:
            server.remove()


if __name__ == "__main__":
    raise SystemExit(main())
