"""The grades that moved between two exports: a regrade's table, per student and cell.

``export`` writes ``FILE-details.csv`` beside each grade import: every cell's points and
the grader's messages, with the hand-in's SHA-256 and the commit of the kit that graded
it. Two of them, before and after a regrade, give the table of what moved, each moved
grade with its messages before and after; a regrade at the same commit of the same
hand-ins lists none.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

from autograder.classroom.lms.layouts import InputError

KEY = ("student", "cell")
NEEDED = ("student", "cell", "points", "sha256", "kit_commit")


@dataclass
class Moved:
    student: str
    cell: str
    before: str
    after: str
    why: str  # the hand-in changed, the kit changed, or neither
    messages_before: list[str] = field(default_factory=list)
    messages_after: list[str] = field(default_factory=list)


def _rows(path: Path) -> dict[tuple, dict]:
    try:
        reader = csv.DictReader(io.StringIO(Path(path).read_text()))
    except OSError as error:
        raise InputError(f"{path} cannot be read ({error}): pass two FILE-details.csv written by export") from None
    missing = [c for c in NEEDED if c not in (reader.fieldnames or [])]
    if missing:
        raise InputError(f"{path} has no column {', '.join(missing)}: pass a FILE-details.csv written by export")
    return {tuple(row[k] for k in KEY): row for row in reader}


def moved_grades(before: Path, after: Path) -> list[Moved]:
    """Cells whose points differ between the two details files, and cells only one of them has."""
    old, new = _rows(before), _rows(after)
    moved = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key, {}), new.get(key, {})
        if a.get("points", "") == b.get("points", "") and a and b:
            continue
        reasons = []
        if a.get("sha256") != b.get("sha256"):
            reasons.append("the hand-in changed")
        if a.get("kit_commit") != b.get("kit_commit"):
            reasons.append(f"the kit changed ({a.get('kit_commit', '—')[:12]} -> {b.get('kit_commit', '—')[:12]})")
        moved.append(Moved(*key, a.get("points", "—") or "—", b.get("points", "—") or "—",
                           "; ".join(reasons) or "same hand-in and kit", _messages(a), _messages(b)))
    return moved


def _messages(row: dict) -> list[str]:
    return [line for line in row.get("messages", "").splitlines() if line.strip()]


def table(moved: list[Moved]) -> str:
    """The moved grades, a row each, with the grader's messages before and after under it."""
    if not moved:
        return "no grade moved"
    lines = [f"{'student':12s} {'cell':28s} {'before':>7s} {'after':>7s}  why"]
    for m in moved:
        lines.append(f"{m.student:12s} {m.cell:28s} {m.before:>7s} {m.after:>7s}  {m.why}")
        for when, messages in (("before", m.messages_before), ("after", m.messages_after)):
            lines += [f"    {when + ':':8s}{message}" for message in messages] or [f"    {when + ':':8s}(no message)"]
    return "\n".join(lines)
