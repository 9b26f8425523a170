"""Run nbgrader end to end on a class: generate, collect, autograde, feedback, export, report.

    python -m autograder.classroom [--folder demo_class] [--students ada,bo,cy,di]

builds a course folder beside nothing of the instructor's (a copy of
``nbgrader_config.py`` and ``source/``), hands in the demo students' notebooks,
runs ``nbgrader autograde`` (one student at a time, so one bad submission cannot
stop the others), ``generate_feedback`` and ``export``, and prints the grade table
and the submissions that need a person's attention.

Exit status 0 when nbgrader graded every hand-in (notes such as a restarted kernel
or a missing notebook are printed, not failures); 3 when some hand-in could not be
graded at all, so the gradebook lacks its grades.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from autograder.bugs import ALL
from autograder.course import make_course_folder
from autograder.repo import ASSIGNMENT, NOTEBOOKS, RELEASE_DIR, ROOT, SOURCE_DIR, tool_env
from autograder.repo import P1_NOTEBOOK as P1
from autograder.repo import P2_NOTEBOOK as P2
from autograder.tasks import TASKS, tasks_of

# Demo students: which notebook each hands in (a catalogue entry, the reference, or the blank release).
DEMO_STUDENTS = {
    "ada": {P1: "reference", P2: "reference"},
    "bo": {P1: "bc_sum_loss", P2: "rand_vs_randn_tau"},
    "cy": {P1: "release", P2: "release"},
    "di": {P1: "no_sigmoid"},  # P2 never handed in
}


@dataclass
class StudentReport:
    name: str
    scores: dict = field(default_factory=dict)  # grade_id -> points
    attention: list = field(default_factory=list)  # what a person should look at


def nbgrader(folder: Path, *args: str, timeout: int | None = None) -> subprocess.CompletedProcess:
    """Run one nbgrader command in the course ``folder``."""
    return subprocess.run([sys.executable, "-m", "nbgrader", *args], cwd=folder, env=tool_env(), capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def _checked(done: subprocess.CompletedProcess, what: str) -> None:
    if done.returncode != 0:
        raise RuntimeError(f"nbgrader {what} failed (exit {done.returncode}):\n{done.stderr[-3000:]}")


def make_course(folder: Path) -> None:
    """A fresh course folder with the assignment generated and in its gradebook."""
    if folder.exists():
        shutil.rmtree(folder)
    make_course_folder(folder)


def hand_in(folder: Path, student: str, notebooks: dict[str, Path]) -> None:
    """Put a student's notebooks where nbgrader collects them and add the student to the gradebook."""
    _checked(nbgrader(folder, "db", "student", "add", student), "db student add")
    target = folder / "submitted" / student / ASSIGNMENT
    target.mkdir(parents=True, exist_ok=True)
    for name, path in notebooks.items():
        shutil.copy(path, target / name)
    (target / "timestamp.txt").write_text("2026-12-01 12:00:00.000000 UTC")


def demo_notebook(kind: str, name: str, scratch: Path) -> Path:
    if kind == "reference":
        return SOURCE_DIR / name
    if kind == "release":
        return RELEASE_DIR / name
    submission = ALL[kind]
    if submission.notebook != name:
        raise ValueError(f"catalogue entry {kind} is a {submission.notebook} submission, not {name}")
    return submission.write(scratch / kind)


UNGRADED = "not graded: "  # how a note starts when the gradebook lacks this student's grades


def autograde(folder: Path, students: list[str], timeout: int = 1800,
              cell_timeout: int | None = None) -> dict[str, list[str]]:
    """``nbgrader autograde`` student by student; what went wrong for each, from the logs.

    ``cell_timeout`` overrides ``Execute.timeout`` of ``nbgrader_config.py`` (seconds per cell).
    """
    attention: dict[str, list[str]] = {}
    extra = [f"--Execute.timeout={cell_timeout}"] if cell_timeout else []
    for student in students:
        notes = []
        try:
            done = nbgrader(folder, "autograde", ASSIGNMENT, "--student", student, "--force", *extra,
                            timeout=timeout)
        except subprocess.TimeoutExpired:
            attention[student] = [f"{UNGRADED}autograde did not finish within {timeout} s"]
            continue
        log = done.stdout + done.stderr
        if done.returncode != 0:
            notes.append(f"{UNGRADED}autograde exited with status {done.returncode}")
        for line in log.splitlines():
            lowered = line.lower()
            if "| ERROR]" in line or ("| WARNING]" in line and ("timeout" in lowered or "kernel" in lowered)):
                notes.append(line.split("]", 1)[-1].strip()[:200])
        attention[student] = list(dict.fromkeys(notes))
    return attention


def export_grades(folder: Path) -> dict[str, dict[str, float]]:
    """Per student, per graded cell, the points in the gradebook (read through nbgrader's API)."""
    from nbgrader.api import Gradebook

    grades: dict[str, dict[str, float]] = {}
    with Gradebook(f"sqlite:///{folder / 'gradebook.db'}") as gradebook:
        for student in gradebook.students:
            scores = {}
            for notebook in NOTEBOOKS:
                for task in tasks_of(notebook):
                    try:
                        grade = gradebook.find_grade(task.grade_id, notebook.removesuffix(".ipynb"), ASSIGNMENT,
                                                     student.id)
                        scores[task.grade_id] = float(grade.score)
                    except Exception:
                        scores[task.grade_id] = None
            grades[student.id] = scores
    return grades


def run_class(folder: Path, students: dict[str, dict[str, str]], feedback: bool = True,
              cell_timeout: int | None = None) -> list[StudentReport]:
    """The whole round: course, hand-ins, autograde, feedback, export. Returns a report per student."""
    folder = folder.resolve()
    make_course(folder)
    scratch = folder / "scratch"
    for student, kinds in students.items():
        hand_in(folder, student, {name: demo_notebook(kind, name, scratch) for name, kind in kinds.items()})
    attention = autograde(folder, list(students), cell_timeout=cell_timeout)
    if feedback:
        done = nbgrader(folder, "generate_feedback", ASSIGNMENT, "--force")
        if done.returncode != 0:
            for student in students:
                attention[student].append("generate_feedback failed: " + done.stderr[-200:])
    done = nbgrader(folder, "export", "--to", str(folder / "grades.csv"))
    grades = export_grades(folder)
    reports = []
    for student in students:
        report = StudentReport(student, grades.get(student, {}), attention.get(student, []))
        missing = [name for name in NOTEBOOKS if name not in students[student]]
        report.attention += [f"{name} was not handed in" for name in missing]
        reports.append(report)
    if done.returncode != 0:
        reports[0].attention.append("nbgrader export failed: " + done.stderr[-200:])
    return reports


def print_table(reports: list[StudentReport]) -> None:
    ids = list(TASKS)
    width = max(len(i) for i in ids)
    print(f"{'task':{width}s} " + " ".join(f"{r.name:>6s}" for r in reports) + "   max")
    for grade_id in ids:
        cells = []
        for report in reports:
            value = report.scores.get(grade_id)
            cells.append(f"{'—' if value is None else f'{value:g}':>6s}")
        print(f"{grade_id:{width}s} " + " ".join(cells) + f"   {TASKS[grade_id].points:g}")
    totals = [sum(v for v in r.scores.values() if v is not None) for r in reports]
    print(f"{'total (autograded)':{width}s} " + " ".join(f"{t:6g}" for t in totals)
          + f"   {sum(t.points for t in TASKS.values()):g}")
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
    args = parser.parse_args(argv)
    unknown = [name for name in args.students.split(",") if name and name not in DEMO_STUDENTS]
    if unknown:
        parser.error(f"unknown demo student(s) {', '.join(unknown)}: choose from {', '.join(DEMO_STUDENTS)}")
    chosen = {name: DEMO_STUDENTS[name] for name in args.students.split(",") if name}
    reports = run_class(args.folder, chosen, cell_timeout=args.cell_timeout)
    print_table(reports)
    if args.json:
        print(json.dumps({r.name: {"scores": r.scores, "attention": r.attention} for r in reports}))
    ungraded = [r.name for r in reports if any(note.startswith(UNGRADED) for note in r.attention)]
    if ungraded:
        print(f"nbgrader could not grade every submission of: {', '.join(ungraded)}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
