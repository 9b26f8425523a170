"""A term on a learning-management system: hand-ins in, grades and feedback out, a similarity report.

    python -m autograder.classroom.lms collect --lms canvas|moodle|gradescope ARCHIVE --roster ROSTER.csv [--folder COURSE]
    python -m autograder.classroom.lms grade [--folder COURSE] [--workers N --db-url postgresql://...]
    python -m autograder.classroom.lms export --lms canvas|moodle --out FILE [--folder COURSE] [--db-url URL] [--scale]
    python -m autograder.classroom.lms similarity [--folder COURSE] [--threshold 0.8]
    python -m autograder.classroom.lms moved BEFORE-details.csv AFTER-details.csv

``collect`` puts each student's notebooks into nbgrader's ``submitted/`` and prints the
collection report (run it, read the report, then ``grade``); ``grade`` runs nbgrader's
autograde and feedback on every hand-in there, one student after another or in parallel
on Dask workers into a PostgreSQL gradebook (:mod:`autograder.classroom.engines`); ``export``
writes the gradebook in the LMS's grade-import format and the feedback in the layout
the LMS takes back in bulk; ``similarity`` lists pairs of hand-ins whose answers are
alike (it grades nothing); ``moved`` lists the grades a regrade changed. Exit status 1 on input that cannot be used (one line says
what and how to fix it), 2 when the exported feedback would show a hidden part, 3 when
``grade`` could not grade some hand-in (the gradebook lacks its grades; its log says why).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from autograder.classroom.lms.layouts import LMS_NAMES, InputError
from autograder.classroom.nbgrader_execute import RERUN_SETTINGS
from autograder.course.paths import ROOT


def _collect(args) -> int:
    from autograder.classroom.lms.collect import collect, report_table

    result = collect(args.lms, args.archive, args.roster, args.folder, zone=args.timezone)
    print(report_table(result.rows))
    problems = result.problems()
    students = len(result.handins)
    print(f"\n{students} students' hand-ins are in {args.folder / 'submitted'}; "
          + (f"{len(problems)} rows need a look (above) before grading" if problems else "nothing needs a look"))
    _say_untimed(args.folder)
    return 0


def _say_untimed(folder: Path) -> None:
    from autograder.classroom.lms.collect import load_handins, untimed

    students = untimed(load_handins(folder))
    if students:
        print(f"no known hand-in time, so nbgrader counts them on time: {', '.join(students)}")


def _grade(args) -> int:
    from autograder.classroom.engines import OneMachine, dask_workers, write_logs
    from autograder.classroom.nbgrader_runner import UNGRADED
    from autograder.course.paths import ASSIGNMENT

    folder = args.folder.resolve()
    students = sorted(p.parent.name for p in (folder / "submitted").glob(f"*/{ASSIGNMENT}") if p.is_dir())
    if not students:
        raise InputError(f"no hand-ins in {folder / 'submitted'}: run `python -m autograder.classroom.lms collect` "
                         "first")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1, not {args.workers}")
    parallel = args.workers is not None or args.scheduler is not None
    if parallel and not (args.db_url or "").startswith("postgresql"):
        raise InputError("grading in parallel needs a gradebook several graders can write at once: pass "
                         "--db-url postgresql://...")
    if not parallel:
        graded = OneMachine().grade(folder, students, args.db_url, rerun=args.rerun)
    else:
        with dask_workers(args.workers, args.scheduler) as engine:
            graded = engine.grade(folder, students, args.db_url, rerun=args.rerun)
    write_logs(folder, graded)
    from autograder.classroom.class_report import write_class_report

    page = write_class_report(folder, args.db_url)
    for student in students:
        for note in graded[student].notes:
            print(f"needs attention: {student}: {note}")
    _say_untimed(folder)
    ungraded = [s for s in students if not graded[s].graded]
    print(f"{len(students) - len(ungraded)} of {len(students)} students graded into "
          f"{args.db_url or folder / 'gradebook.db'}; each one's log is in {folder / 'logs'}; the class report: {page}")
    if ungraded:
        print(f"{UNGRADED}{', '.join(ungraded)}", file=sys.stderr)
        return 3
    return 0


def _export(args) -> int:
    from autograder.classroom.lms.export import LeakFound, export

    try:
        written = export(args.lms, args.out, args.folder, db_url=args.db_url, roster_path=args.roster,
                         feedback=args.feedback, per_task=args.per_task, column=args.column, scale=args.scale)
    except LeakFound as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for line in written.notes:
        print(line)
    for path in written.paths:
        print(f"wrote {path}")
    return 0


def _similarity(args) -> int:
    from autograder.classroom.similarity import class_report

    print(class_report(args.folder, threshold=args.threshold))
    return 0


def _moved(args) -> int:
    from autograder.classroom.lms.regrade import moved_grades, table

    print(table(moved_grades(args.before, args.after)))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m autograder.classroom.lms", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    folder_help = "the nbgrader course root (default: this kit's root)"

    collect = commands.add_parser("collect", help="hand-ins from an LMS's download into submitted/")
    collect.add_argument("--lms", choices=LMS_NAMES, required=True)
    collect.add_argument("archive", type=Path, help="the LMS's bulk download (a zip, or the folder it unpacked to)")
    collect.add_argument("--roster", type=Path, required=True, help="the LMS's roster export (CSV)")
    collect.add_argument("--folder", type=Path, default=ROOT, help=folder_help)
    collect.add_argument("--timezone", default="UTC",
                         help="Moodle: the time zone of the worksheet's dates, that of the user who downloaded it "
                              "(their profile's; default UTC)")

    grade = commands.add_parser("grade", help="nbgrader autograde and feedback for every hand-in in submitted/")
    grade.add_argument("--folder", type=Path, default=ROOT, help=folder_help)
    grade.add_argument("--db-url", help="the gradebook's database (default: the course folder's gradebook.db; "
                                        "in parallel: postgresql://...)")
    grade.add_argument("--rerun", choices=RERUN_SETTINGS, default=None,
                       help="what the kernel runs again (default: RestartingExecute.rerun of nbgrader_config.py)")
    engine = grade.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, help="grade in parallel on a local Dask cluster of N workers")
    engine.add_argument("--scheduler", help="grade in parallel on the Dask cluster at this address")

    export = commands.add_parser("export", help="grades and feedback in the LMS's import formats")
    export.add_argument("--lms", choices=("canvas", "moodle"), required=True)
    export.add_argument("--out", type=Path, required=True, help="the grade-import CSV to write")
    export.add_argument("--folder", type=Path, default=ROOT, help=folder_help)
    export.add_argument("--db-url", help="the gradebook's database (default: the course folder's gradebook.db)")
    export.add_argument("--roster", type=Path, help="the roster export (default: the one collect recorded)")
    export.add_argument("--feedback", type=Path,
                        help="where the feedback goes (default: beside --out; Moodle: a zip, Canvas: a folder)")
    export.add_argument("--per-task", action="store_true",
                        help="Canvas: a column per graded cell beside the total (Canvas makes each a new column)")
    export.add_argument("--scale", action="store_true",
                        help="write each grade in the LMS's points for the assignment where they differ from the "
                             "gradebook's total (default: stop and say so)")
    export.add_argument("--column", help="Canvas: the assignment's column, e.g. 'hw1 (4242)' (default: the "
                                         "roster's column named after the assignment)")

    similar = commands.add_parser("similarity", help="pairs of hand-ins with alike answers (informs, grades nothing)")
    similar.add_argument("--folder", type=Path, default=ROOT, help=folder_help)
    similar.add_argument("--threshold", type=float, default=0.8, help="similarity from 0 to 1 at which a pair is "
                                                                      "listed (default 0.8)")

    moved = commands.add_parser("moved", help="the grades that moved between two exports' details files")
    moved.add_argument("before", type=Path, help="FILE-details.csv of the earlier export")
    moved.add_argument("after", type=Path, help="FILE-details.csv of the regrade's export")
    args = parser.parse_args(argv)
    try:
        return {"collect": _collect, "grade": _grade, "export": _export, "similarity": _similarity,
                "moved": _moved}[args.command](args)
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
