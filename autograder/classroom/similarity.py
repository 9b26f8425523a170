"""A similarity report over a class's answer cells: pairs alike after normalising, and copies of the solution.

Each hand-in's answer cells (found as the repair finds them, :func:`autograder.grading.repair.repair`)
are normalised: comments and layout go, every string literal becomes ``S`` and every
number ``0``, and every name the student chose becomes ``V``, ``self.``'s attributes
included (a library's attributes, Python's builtins, keywords and the names the
notebook imports stay: a copier rarely changes them, and they carry the code's meaning). Lines that are the release's stub
(the signatures, ``raise NotImplementedError()``) are left out, so blank hand-ins are
not alike. Two hand-ins' score is the share of their token 5-grams they have in common
(Jaccard), over all answer cells. Pairs at or above the threshold are listed with the
cells side by side, lines they share marked ``=``; a hand-in whose normalised answers
are the reference solution's is said too. The report informs a person; it grades nothing.
"""

from __future__ import annotations

import builtins
import json
import keyword
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, RELEASE_DIR, source_notebook

GRAM = 5  # tokens per fingerprint: long enough that two honest answers rarely share many by chance
MIN_GRAMS = 8  # a hand-in with fewer fingerprints than this (a blank one) is in no pair
THRESHOLD = 0.8

TOKEN = re.compile(r"""(?P<str>[rbfuRBFU]{0,2}(?:'(?:\\.|[^'\\])*'|"(?:\\.|[^"\\])*"))|(?P<num>\d[\d_]*\.?\d*(?:[eE][-+]?\d+)?|\.\d+)"""
                   r"""|(?P<name>[A-Za-z_]\w*)|(?P<comment>\#.*)|(?P<op>\S)""")
TRIPLE = re.compile(r'[rbfuRBFU]{0,2}("""|\'\'\')(?:.|\n)*?\1')
KEPT = set(keyword.kwlist) | set(dir(builtins)) | {"self", "cls"}


def _text(cell) -> str:
    source = cell.get("source", "")
    return "".join(source) if isinstance(source, list) else source


@lru_cache(maxsize=None)
def imported_names(notebook_name: str) -> frozenset:
    """Names the release notebook imports (``torch``, ``nn``, ``F``): kept as they are when normalising."""
    release = json.loads((RELEASE_DIR / notebook_name).read_text())
    names = set()
    for cell in release["cells"]:
        for line in _text(cell).splitlines():
            found = re.match(r"\s*(?:from\s+\S+\s+)?import\s+(.+)", line)
            if found:
                for part in found.group(1).strip("()").split(","):
                    bits = part.split()
                    if bits:
                        names.add(bits[-1].split(".")[0])
    return frozenset(names)


def normalised_line(line: str, kept: frozenset) -> tuple:
    out, after_dot, after_self = [], False, False
    for match in TOKEN.finditer(line):
        kind, value = match.lastgroup, match.group()
        if kind == "comment":
            break
        if kind == "str":
            out.append("S")
        elif kind == "num":
            out.append("0")
        elif kind == "name":
            # a library's attribute (torch.relu) stays; the student's own (self.fc1) is a chosen name
            chosen = after_self or not (after_dot or value in KEPT or value in kept)
            out.append("V" if chosen else value)
        else:
            out.append(value)
        after_self = value == "." and out[-2:-1] == ["self"]
        after_dot = value == "."
    return tuple(out)


def normalised(code: str, kept: frozenset, stub: set) -> list[tuple[str, tuple]]:
    """``(line as written, its tokens)`` for each line of ``code`` that holds code and is not the stub's."""
    code = TRIPLE.sub('""', code)
    lines = []
    for line in code.splitlines():
        tokens = normalised_line(line, kept)
        if tokens and tokens not in stub:
            lines.append((line.rstrip(), tokens))
    return lines


@dataclass
class HandIn:
    student: str
    cells: dict[str, list[tuple[str, tuple]]] = field(default_factory=dict)  # grade id -> normalised lines
    notebooks: dict[str, dict[str, list]] = field(default_factory=dict)  # notebook -> its grade ids' lines

    def grams(self, grade_id: str | None = None) -> set:
        found = set()
        for gid, lines in self.cells.items():
            if grade_id is not None and gid != grade_id:
                continue
            tokens = [t for _, line in lines for t in line]
            found.update((gid, tuple(tokens[i:i + GRAM])) for i in range(max(1, len(tokens) - GRAM + 1)) if tokens)
        return found


def _answer_cells(notebook: dict, name: str) -> dict[str, str]:
    """``{grade id: code}`` of the code answer cells of a hand-in (or the instructor's notebook)."""
    from autograder.grading.repair import Unrecognised, release_notebook, repair

    try:
        notebook = repair(notebook, release_notebook(name)).notebook
    except Unrecognised:
        return {}
    out = {}
    for cell in notebook["cells"]:
        meta = cell.get("metadata", {}).get("nbgrader", {}) or {}
        if meta.get("solution") and not meta.get("grade") and cell.get("cell_type") == "code":
            out[meta["grade_id"]] = _text(cell)
    return out


@lru_cache(maxsize=None)
def _stubs(name: str) -> dict[str, frozenset]:
    release = json.loads((RELEASE_DIR / name).read_text())
    kept = imported_names(name)
    return {gid: frozenset(tokens for _, tokens in normalised(code, kept, set()))
            for gid, code in _answer_cells(release, name).items()}


def read_hand_in(student: str, notebooks: dict[str, dict]) -> HandIn:
    """A hand-in's normalised answer cells; ``notebooks``: course notebook name -> notebook JSON."""
    hand_in = HandIn(student)
    for name, notebook in notebooks.items():
        kept, stubs = imported_names(name), _stubs(name)
        for gid, code in _answer_cells(notebook, name).items():
            lines = normalised(code, kept, stubs.get(gid, frozenset()))
            if lines:
                hand_in.cells[gid] = lines
                hand_in.notebooks.setdefault(name, {})[gid] = lines
    return hand_in


def read_class(folder: Path) -> list[HandIn]:
    """Every hand-in in the course ``folder``'s ``submitted/STUDENT/hw1/``."""
    hand_ins = []
    for student in sorted(p for p in (Path(folder) / "submitted").glob("*") if p.is_dir()):
        notebooks = {}
        for name in NOTEBOOKS:
            path = student / ASSIGNMENT / name
            try:
                notebooks[name] = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
        hand_ins.append(read_hand_in(student.name, notebooks))
    return hand_ins


@dataclass
class Pair:
    first: HandIn
    second: HandIn
    score: float
    cells: dict[str, float]  # grade id -> that cell's score


def jaccard(a: set, b: set) -> float:
    return len(a & b) / len(a | b) if a | b else 0.0


def similar_pairs(hand_ins: list[HandIn], threshold: float = THRESHOLD) -> list[Pair]:
    """Pairs whose answers' fingerprints overlap by ``threshold`` or more, most alike first."""
    grams = {h.student: h.grams() for h in hand_ins}
    pairs = []
    for i, first in enumerate(hand_ins):
        for second in hand_ins[i + 1:]:
            a, b = grams[first.student], grams[second.student]
            if min(len(a), len(b)) < MIN_GRAMS:
                continue
            score = jaccard(a, b)
            if score >= threshold:
                shared = sorted(set(first.cells) & set(second.cells))
                pairs.append(Pair(first, second, score,
                                  {g: jaccard(first.grams(g), second.grams(g)) for g in shared}))
    return sorted(pairs, key=lambda p: -p.score)


@lru_cache(maxsize=None)
def _reference(name: str) -> dict:
    notebook = json.loads(source_notebook(name).read_text())
    return read_hand_in("reference", {name: notebook}).notebooks.get(name, {})


def copies_of_the_reference(hand_ins: list[HandIn]) -> list[tuple[str, str]]:
    """``(student, notebook)`` where every answer cell is the reference solution's, once normalised."""
    found = []
    for hand_in in hand_ins:
        for name, cells in hand_in.notebooks.items():
            reference = _reference(name)
            if reference and {g: [t for _, t in lines] for g, lines in cells.items()} == \
                    {g: [t for _, t in lines] for g, lines in reference.items()}:
                found.append((hand_in.student, name))
    return found


def side_by_side(left: list[tuple[str, tuple]], right: list[tuple[str, tuple]], width: int = 48) -> list[str]:
    """Two cells in two columns; ``=`` marks a line whose normalised tokens the other cell has too."""
    left_keys, right_keys = {t for _, t in left}, {t for _, t in right}

    def dedented(lines):  # the cells' common indentation takes no room in the columns
        indent = min((len(text) - len(text.lstrip()) for text, _ in lines), default=0)
        return [(text[indent:], tokens) for text, tokens in lines]

    left, right = dedented(left), dedented(right)
    rows = []
    for index in range(max(len(left), len(right))):
        cells = []
        for lines, other in ((left, right_keys), (right, left_keys)):
            if index < len(lines):
                text, tokens = lines[index]
                cells.append(f"{'=' if tokens in other else ' '} {text[:width - 2]:{width - 2}s}")
            else:
                cells.append(" " * width)
        rows.append(" | ".join(cells).rstrip())
    return rows


def report(hand_ins: list[HandIn], threshold: float = THRESHOLD) -> str:
    lines = [f"Similarity of {len(hand_ins)} hand-ins' answer cells (names, literals and layout normalised, the "
             "release's stub left out). It informs; it grades nothing."]
    pairs = similar_pairs(hand_ins, threshold)
    lines.append(f"\npairs at or above {threshold:.2f}: {len(pairs) or 'none'}")
    for pair in pairs:
        lines.append(f"\n{pair.first.student} ~ {pair.second.student}: {pair.score:.2f}")
        for gid, score in pair.cells.items():
            lines.append(f"  {gid} ({score:.2f})")
            lines.append(f"    {pair.first.student:48s} | {pair.second.student}")
            lines += [f"    {row}" for row in side_by_side(pair.first.cells[gid], pair.second.cells[gid])]
    copies = copies_of_the_reference(hand_ins)
    lines.append(f"\nidentical to the reference solution once normalised: {len(copies) or 'none'}")
    lines += [f"  {student}: {name}" for student, name in copies]
    return "\n".join(lines)


def class_report(folder: Path, threshold: float = THRESHOLD) -> str:
    """The report over the course ``folder``'s ``submitted/``."""
    return report(read_class(folder), threshold)
