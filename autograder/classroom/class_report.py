"""The class report: one static HTML page per assignment that an instructor opens from disk, offline.

    python -m autograder.classroom.class_report [--folder COURSE] [--db-url URL]

Written after every class round (``python -m autograder.classroom`` and ``... lms grade``)
into the course folder's ``reports/ASSIGNMENT.html``. Per task, the distribution of points;
the grader's messages grouped by cause, with the hand-ins each one met; the hand-ins that
need a person (not graded, repaired, a restarted kernel, no known time, late by the LMS's
record, a notebook not handed in); the similarity report's pairs; and a link to each
student's feedback. Everything is read from the course folder and the gradebook, and the
page fetches nothing: no script, no style sheet, no font or image from anywhere.
"""

from __future__ import annotations

import argparse
import html
import json
import re
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from autograder.course.paths import ASSIGNMENT, NOTEBOOKS
from autograder.course.tasks import TASKS
from flappy.files import atomic_open

REPORTS = "reports"  # in the course folder
NOTES_FILE = "needs_attention.json"  # in the course folder's logs/, written by each round (engines.write_logs)
MEASURED = "measured by the grader:"  # a line that reports, not a cause of lost points
NUMBER = re.compile(r"\d+(?:[.,]\d+)?")

STYLE = """body{font:15px/1.45 system-ui,sans-serif;margin:2em auto;max-width:70em;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{margin-top:1.6em;border-bottom:1px solid #ccc}table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left;vertical-align:top}th{background:#f3f3f3}
.n{text-align:right}
pre{background:#f7f7f7;padding:.5em;overflow-x:auto;font-size:12px}.muted{color:#666}"""


def written_answers() -> dict[str, tuple[str, float]]:
    """The written answers, graded by hand: grade id -> ``(notebook, points)``, from the release notebooks."""
    from autograder.course.paths import RELEASE_DIR

    found = {}
    for name in NOTEBOOKS:
        for cell in json.loads((RELEASE_DIR / name).read_text())["cells"]:
            meta = cell.get("metadata", {}).get("nbgrader", {})
            if meta.get("grade") and meta.get("grade_id") not in TASKS:
                found[meta["grade_id"]] = (name, float(meta.get("points", 0)))
    return found


def read_grades(folder: Path | None, db_url: str | None = None, only: list[str] | None = None,
                written: bool = False) -> dict[str, dict[str, float | None]]:
    """Per student, per graded cell, the points in the gradebook (read through nbgrader's API); None where none.

    The gradebook is ``db_url``, or the SQLite file of the course ``folder``; ``only``
    limits it to those students. The autograded tasks' cells, and with ``written`` the
    written answers too (their points as given by hand; None until a person gave them).
    """
    with _gradebook(folder, db_url) as gradebook:
        return _grades_in(gradebook, only, written)


def _gradebook(folder: Path | None, db_url: str | None):
    from nbgrader.api import Gradebook

    return Gradebook(db_url or f"sqlite:///{folder / 'gradebook.db'}")


def _grades_in(gradebook, only: list[str] | None, written: bool) -> dict[str, dict[str, float | None]]:
    cells = [(t.grade_id, t.notebook, False) for t in TASKS.values()]
    if written:
        cells += [(grade_id, name, True) for grade_id, (name, _) in written_answers().items()]
    grades: dict[str, dict[str, float | None]] = {}
    for student in gradebook.students:
        if only is not None and student.id not in only:
            continue
        scores = {}
        for grade_id, notebook, by_hand in cells:
            try:
                grade = gradebook.find_grade(grade_id, notebook.removesuffix(".ipynb"), ASSIGNMENT, student.id)
                score = grade.manual_score if by_hand else grade.score
                scores[grade_id] = None if score is None else float(score)
            except Exception:
                scores[grade_id] = None
        grades[student.id] = scores
    return grades


@dataclass
class ClassData:
    """What the page shows, read from the course folder: every list keyed by student."""

    students: list[str]
    grades: dict[str, dict[str, float | None]]
    messages: dict[str, dict[str, list[str]]]  # student -> grade id -> the grader's messages
    attention: dict[str, list[str]] = field(default_factory=dict)
    feedback: dict[str, list[Path]] = field(default_factory=dict)
    pairs: list[tuple[str, str, float]] = field(default_factory=list)
    copies: list[tuple[str, str]] = field(default_factory=list)


def graded_messages(notebook: dict) -> dict[str, list[str]]:
    """The grader's lines in an autograded notebook's graded cells: grade id -> messages (``- ...`` lines)."""
    found = {}
    for cell in notebook.get("cells", []):
        grade_id = cell.get("metadata", {}).get("nbgrader", {}).get("grade_id")
        if grade_id not in TASKS:
            continue
        lines = []
        for output in cell.get("outputs", []):
            text = output.get("text", "")
            text = "".join(text) if isinstance(text, list) else text
            lines += [line[2:].strip() for line in text.splitlines() if line.startswith("- ")]
        found[grade_id] = lines
    return found


def _read_json(path: Path, default):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return default


def _lms_attention(folder: Path) -> dict[str, list[str]]:
    """What the LMS's record says a person should see: a hand-in with no known time, one the LMS marked late."""
    from autograder.classroom.lms.collect import LMS_FOLDER

    notes: dict[str, list[str]] = defaultdict(list)
    for student, notebooks in _read_json(folder / LMS_FOLDER / "handins.json", {}).items():
        for name, used in sorted(notebooks.items()):
            if not used.get("submitted"):
                notes[student].append(f"{name}: no known hand-in time (late or not cannot be told)")
            if used.get("late_on_lms"):
                notes[student].append(f"{name}: late by the LMS's record")
    return notes


def _late_in_the_gradebook(gradebook) -> dict[str, list[str]]:
    """Hand-ins nbgrader counts late: their time (the LMS's, in ``timestamp.txt``) after the assignment's due date."""
    notes: dict[str, list[str]] = {}
    for student in gradebook.students:
        try:
            late = float(gradebook.find_submission(ASSIGNMENT, student.id).total_seconds_late or 0)
        except Exception:
            continue
        if late > 0:
            notes[student.id] = [f"handed in {late / 3600:.1f} h after the due date (nbgrader's late penalty "
                                 "applies, if the course set one)"]
    return notes


def read_class(folder: Path, db_url: str | None = None, notes: dict[str, list[str]] | None = None) -> ClassData:
    """Everything the page shows of the course ``folder``; ``notes``: the round's own (default: its saved file)."""
    from autograder.classroom import similarity

    folder = Path(folder)
    with _gradebook(folder, db_url) as gradebook:  # opened once: nbgrader's API checks its schema at each open
        grades, late = _grades_in(gradebook, None, written=True), _late_in_the_gradebook(gradebook)
    students = sorted(set(grades) | {p.name for p in (folder / "submitted").glob("*") if p.is_dir()})
    attention = {s: list(v) for s, v in (notes if notes is not None else
                                          _read_json(folder / "logs" / NOTES_FILE, {})).items()}
    for source in (_lms_attention(folder), late):
        for student, more in source.items():
            attention.setdefault(student, []).extend(more)
    messages, feedback = {}, {}
    for student in students:
        handed = folder / "submitted" / student / ASSIGNMENT
        for name in NOTEBOOKS:
            if handed.is_dir() and not (handed / name).exists():
                attention.setdefault(student, []).append(f"{name} was not handed in")
            graded = folder / "autograded" / student / ASSIGNMENT / name
            if graded.exists():
                messages.setdefault(student, {}).update(graded_messages(_read_json(graded, {})))
        feedback[student] = sorted((folder / "feedback" / student / ASSIGNMENT).glob("*.html"))
    attention = {s: list(dict.fromkeys(v)) for s, v in attention.items() if v}
    hand_ins = similarity.read_class(folder)
    pairs = [(p.first.student, p.second.student, p.score) for p in similarity.similar_pairs(hand_ins)]
    return ClassData(students, grades, messages, attention, feedback, pairs,
                     similarity.copies_of_the_reference(hand_ins))


def causes(data: ClassData) -> dict[str, list[tuple[str, list[str]]]]:
    """Per task, the grader's messages grouped by cause (numbers aside): ``[(an example, students)]``, most met first."""
    grouped: dict[str, dict[str, tuple[str, list[str]]]] = {}
    for student, tasks in data.messages.items():
        for grade_id, lines in tasks.items():
            for line in lines:
                if line.startswith(MEASURED):
                    continue
                key = NUMBER.sub("#", line)
                example, who = grouped.setdefault(grade_id, {}).setdefault(key, (line, []))
                if student not in who:
                    who.append(student)
    return {g: sorted(by.values(), key=lambda item: (-len(item[1]), item[0])) for g, by in grouped.items()}


def _histogram_svg(scores: list[float | None], maximum: float) -> str:
    """Points of one task as an inline SVG bar chart: one bar per score met, and "not graded" (—)."""
    counts = Counter("—" if s is None else f"{s:g}" for s in scores)
    keys = sorted((k for k in counts if k != "—"), key=float) + (["—"] if "—" in counts else [])
    top, bar, step, height = max(counts.values(), default=1), 26, 34, 48
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{step * max(len(keys), 1) + 8}" height="{height + 30}" '
             'role="img">']
    for i, key in enumerate(keys):
        h = height * counts[key] / top
        x = 4 + step * i
        colour = "#999" if key == "—" else ("#2a7" if float(key) >= maximum else "#d84")
        parts.append(f'<rect x="{x}" y="{height + 12 - h}" width="{bar}" height="{h}" fill="{colour}"/>'
                     f'<text x="{x + bar / 2}" y="{height + 9 - h}" font-size="10" text-anchor="middle">'
                     f'{counts[key]}</text><text x="{x + bar / 2}" y="{height + 25}" font-size="10" '
                     f'text-anchor="middle">{html.escape(key)}</text>')
    parts.append("</svg>")
    return "".join(parts)


def _link(target: Path, page: Path) -> str:
    import os

    return html.escape(Path(os.path.relpath(target, page.parent)).as_posix(), quote=True)


def _tasks_section(data: ClassData) -> list[str]:
    out = ["<h2>Points per task</h2>", "<p class=muted>How many students scored each number of points (green: full "
           "marks; —: no grade in the gradebook).</p>",
           "<table><tr><th>task</th><th>notebook</th><th class=n>points</th><th class=n>mean</th>"
           "<th class=n>full marks</th><th>students per score</th></tr>"]
    rows = [(g, t.notebook, t.points) for g, t in TASKS.items()]
    rows += [(g, f"{name} (by hand)", points) for g, (name, points) in written_answers().items()]
    for grade_id, notebook, points in rows:
        scores = [data.grades.get(s, {}).get(grade_id) for s in data.students]
        given = [s for s in scores if s is not None]
        mean = f"{sum(given) / len(given):.2f}" if given else "—"
        full = sum(1 for s in given if s >= points)
        out.append(f"<tr><td>{html.escape(grade_id)}</td><td>{html.escape(notebook)}</td>"
                   f"<td class=n>{points:g}</td><td class=n>{mean}</td><td class=n>{full} of {len(scores)}</td>"
                   f"<td>{_histogram_svg(scores, points)}</td></tr>")
    return out + ["</table>"]


def _causes_section(data: ClassData) -> list[str]:
    out = ["<h2>The grader's messages, by cause</h2>"]
    grouped = causes(data)
    if not grouped:
        return out + ["<p>No check lost points.</p>"]
    out.append("<table><tr><th>task</th><th>what the grader said (an example)</th><th class=n>hand-ins</th>"
               "<th>who</th></tr>")
    for grade_id in [g for g in TASKS if g in grouped]:
        for example, who in grouped[grade_id]:
            names = ", ".join(_student_link(s, data) for s in who)
            out.append(f"<tr><td>{html.escape(grade_id)}</td><td>{html.escape(example)}</td>"
                       f"<td class=n>{len(who)}</td><td>{names}</td></tr>")
    return out + ["</table>"]


def _student_link(student: str, data: ClassData) -> str:
    files = data.feedback.get(student) or []
    label = html.escape(student)
    return f'<a href="#student-{label}">{label}</a>' if files else label


def _attention_section(data: ClassData) -> list[str]:
    out = ["<h2>Hand-ins that need a person</h2>"]
    if not data.attention:
        return out + ["<p>None.</p>"]
    out.append("<table><tr><th>student</th><th>what to look at</th></tr>")
    for student, notes in sorted(data.attention.items()):
        out.append(f"<tr><td>{html.escape(student)}</td><td>"
                   + "<br>".join(html.escape(note) for note in notes) + "</td></tr>")
    return out + ["</table>"]


def _similarity_section(data: ClassData) -> list[str]:
    from autograder.classroom.similarity import THRESHOLD

    out = [f"<h2>Similar hand-ins</h2><p class=muted>Pairs whose normalised answer cells overlap by "
           f"{THRESHOLD:.2f} or more (<code>python -m autograder.classroom.lms similarity</code> shows them side by "
           "side). It informs; it grades nothing.</p>"]
    if data.pairs:
        out.append("<table><tr><th>pair</th><th class=n>score</th></tr>")
        out += [f"<tr><td>{html.escape(a)} ~ {html.escape(b)}</td><td class=n>{score:.2f}</td></tr>"
                for a, b, score in data.pairs]
        out.append("</table>")
    else:
        out.append("<p>No pair.</p>")
    copies = ", ".join(f"{html.escape(s)} ({html.escape(n)})" for s, n in data.copies)
    return out + [f"<p>Identical to the reference solution once normalised: {copies or 'none'}.</p>"]


def _students_section(data: ClassData, page: Path) -> list[str]:
    out = ["<h2>Students</h2><table><tr><th>student</th><th class=n>autograded</th><th class=n>written "
           "(by hand)</th><th class=n>total</th><th>feedback</th></tr>"]
    written = written_answers()
    maximum, written_maximum = sum(t.points for t in TASKS.values()), sum(p for _, p in written.values())
    for student in data.students:
        mine = data.grades.get(student, {})
        auto = [mine.get(g) for g in TASKS if mine.get(g) is not None]
        by_hand = [mine.get(g) for g in written if mine.get(g) is not None]
        cells = [f"{sum(auto):g} / {maximum:g}" if auto else "not graded",
                 f"{sum(by_hand):g} / {written_maximum:g}" + ("" if len(by_hand) == len(written) else
                                                              f" ({len(written) - len(by_hand)} to grade)"),
                 f"{sum(auto) + sum(by_hand):g} / {maximum + written_maximum:g}"]
        links = " ".join(f'<a href="{_link(path, page)}">{html.escape(path.stem)}</a>'
                         for path in data.feedback.get(student, [])) or "none"
        out.append(f'<tr id="student-{html.escape(student)}"><td>{html.escape(student)}</td>'
                   + "".join(f"<td class=n>{c}</td>" for c in cells) + f"<td>{links}</td></tr>")
    return out + ["</table>"]


def render(data: ClassData, page: Path) -> str:
    """The page for ``data``, its links relative to where it is written (``page``)."""
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = [f"<h1>{html.escape(ASSIGNMENT)}: the class after grading</h1>",
            f"<p class=muted>{len(data.students)} students; written {when}. Points as the gradebook holds them; "
            "the written answers are graded by hand in Formgrader (run this page again after: <code>python -m "
            "autograder.classroom.class_report</code>).</p>",
            *_tasks_section(data), *_causes_section(data), *_attention_section(data),
            *_similarity_section(data), *_students_section(data, page)]
    return ("<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8>"
            "<meta http-equiv=Content-Security-Policy content=\"default-src 'none'; style-src 'unsafe-inline'; "
            "img-src data:\">"
            f"<title>{html.escape(ASSIGNMENT)} class report</title><style>{STYLE}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def write_class_report(folder: Path, db_url: str | None = None, notes: dict[str, list[str]] | None = None) -> Path:
    """Write ``reports/ASSIGNMENT.html`` in the course ``folder`` (whole or not at all); returns its path."""
    page = Path(folder) / REPORTS / f"{ASSIGNMENT}.html"
    page.parent.mkdir(exist_ok=True)
    text = render(read_class(folder, db_url, notes), page)
    with atomic_open(page, "w") as handle:
        handle.write(text)
    return page


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m autograder.classroom.class_report",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--folder", type=Path, default=Path("."), help="the course folder (default: here)")
    parser.add_argument("--db-url", help="the gradebook's database (default: the course's gradebook.db)")
    args = parser.parse_args(argv)
    print(write_class_report(args.folder.resolve(), args.db_url))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
