"""nbgrader end to end: generate, hand in, autograde, feedback, export, as instructors run it."""

import json
import re
from html import unescape
from pathlib import Path

import pytest

from autograder.classroom.class_round import export_grades, print_table, run_class
from autograder.course.paths import ASSIGNMENT, RELEASE_DIR, SOURCE_DIR
from autograder.course.paths import P1_NOTEBOOK as P1
from autograder.course.paths import P2_NOTEBOOK as P2
from autograder.course.tasks import TASKS


def _edited_release_p1(path: Path, edit) -> Path:
    """The P1 release with each cell replaced by ``edit(cell, grade_id, source_cells_by_id)`` (a list of cells)."""
    source = json.loads((SOURCE_DIR / P1).read_text())
    release = json.loads((RELEASE_DIR / P1).read_text())
    by_id = {c["metadata"].get("nbgrader", {}).get("grade_id"): c for c in source["cells"]}
    cells = []
    for cell in release["cells"]:
        cells += edit(cell, cell["metadata"].get("nbgrader", {}).get("grade_id"), by_id)
    release["cells"] = cells
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(release))
    return path


def _code_cell(source: str) -> dict:
    return {"cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [], "source": source}


def _saboteur_p1(folder: Path) -> Path:
    """A P1 hand-in whose Task 1 is right, whose Task 2 cell writes to stderr and raises, and which
    deleted the test cell of Task 2."""

    def edit(cell, grade_id, by_id):
        if grade_id == "test_bc_loss":
            return []
        if grade_id == "bc_policy":
            return [dict(cell, source=by_id["bc_policy"]["source"])]
        if grade_id == "bc_loss":
            return [dict(cell, source="import sys\nsys.stderr.write('eve was here\\n')\nraise RuntimeError('nope')\n")]
        return [cell]

    return _edited_release_p1(folder / "eve" / P1, edit)


@pytest.mark.slow
def test_a_class_round_trip_in_parallel_into_postgres(tmp_path, capsys):
    """Two Dask workers grade a class into a PostgreSQL gradebook: the reference, two catalogue bugs, the
    blank release and a saboteur get, to the point, what one-at-a-time grading into SQLite gives them (the
    catalogue's expectations, which the SQLite tests of this module and the catalogue test hold it to)."""
    from distributed import Client

    import autograder.classroom.class_round as classroom
    from autograder.course.bugs import ALL
    from autograder.classroom.gradebook_db import PostgresServer
    from autograder.classroom.engines import DaskWorkers, start_local_cluster

    eve = _saboteur_p1(tmp_path / "handins")
    # ada hands in the reference P2 only: P1's reference path is bo's and di's but for one bug each, and
    # the longest task (P1 then P2 on one worker) would set the test's length.
    students = {"ada": {P2: "reference"}, "bo": {P1: "bc_sum_loss"}, "di": {P1: "no_sigmoid"},
                "cy": {P1: "release", P2: "release"}, "eve": {P1: "eve"}}
    original = classroom.demo_notebook
    classroom.demo_notebook = lambda kind, name, scratch: eve if kind == "eve" else original(kind, name, scratch)
    course = tmp_path / "course"
    try:
        with PostgresServer() as server, start_local_cluster(2) as cluster, Client(cluster) as client:
            reports = {r.name: r for r in classroom.run_class(course, students, DaskWorkers(client), server.url)}
            in_the_gradebook = export_grades(None, server.url)
    finally:
        classroom.demo_notebook = original
    ada = {g: float(t.points) if t.notebook == P2 else 0.0 for g, t in TASKS.items()}
    p1 = [g for g, t in TASKS.items() if t.notebook == P1]
    assert reports["ada"].scores == ada, reports["ada"]
    for name, bug in (("bo", "bc_sum_loss"), ("di", "no_sigmoid")):
        assert {g: reports[name].scores[g] for g in p1} == ALL[bug].expected(), reports[name]
    assert reports["cy"].scores == {g: 0.0 for g in TASKS}
    eve_scores = reports["eve"].scores
    assert eve_scores["test_bc_policy"] == 3 and eve_scores["test_bc_loss"] == 0 and eve_scores["test_bc_easy"] == 0
    assert any("not handed in" in note for note in reports["eve"].attention)
    assert set(in_the_gradebook) == set(students) and in_the_gradebook["ada"] == ada
    # Feedback came back from the workers for everyone, and shows the grader call, not the checks.
    for name, kinds in students.items():
        for notebook in kinds:
            assert (course / "feedback" / name / ASSIGNMENT / notebook.replace(".ipynb", ".html")).exists()
            assert (course / "autograded" / name / ASSIGNMENT / notebook).exists()
        assert (course / "logs" / f"{name}.log").read_text()
    html = (course / "feedback" / "ada" / ASSIGNMENT / P2.replace(".ipynb", ".html")).read_text()
    feedback = unescape(re.sub(r"<[^>]+>", "", html))  # the code is syntax-highlighted span by span
    assert 'check("test_fm_sample")' in feedback
    # The visible checks are in the notebook on purpose; the hidden ones (autograder/grading/checks) must not be.
    assert "def check_" not in feedback and "autograder.probes" not in feedback and "mark.points" not in feedback
    print_table(list(reports.values()))
    assert "needs attention: eve" in capsys.readouterr().out


def _hanging_and_dying_p1(folder: Path) -> Path:
    """A P1 hand-in with both answers right, then a cell that never ends and one that kills its kernel."""

    def edit(cell, grade_id, by_id):
        if grade_id in ("bc_policy", "bc_loss"):
            return [dict(cell, source=by_id[grade_id]["source"])]
        if grade_id == "test_bc_loss":
            return [cell, _code_cell("while True:\n    pass\n"), _code_cell("import os\nos._exit(1)\n")]
        return [cell]

    return _edited_release_p1(folder / "vic" / P1, edit)


@pytest.mark.slow
def test_a_hanging_cell_and_a_dead_kernel_cost_only_their_own_cells(tmp_path):
    """Stock nbgrader drops a whole submission whose kernel dies; here the kernel is restarted and the
    hidden checks, which read the file, grade everything the student wrote."""
    import autograder.classroom.class_round as classroom

    vic = _hanging_and_dying_p1(tmp_path / "handins")
    original = classroom.demo_notebook
    classroom.demo_notebook = lambda kind, name, scratch: vic if kind == "vic" else original(kind, name, scratch)
    try:
        (report,) = run_class(tmp_path / "course", {"vic": {P1: "vic"}}, cell_timeout=20, rerun="all_but_studies")
    finally:
        classroom.demo_notebook = original
    p1_tasks = {g: float(t.points) for g, t in TASKS.items() if t.notebook == P1}
    assert {g: report.scores[g] for g in p1_tasks} == p1_tasks, report
    assert any("Kernel died in cell" in note for note in report.attention), report.attention
    assert any("Timeout" in note or "timeout" in note for note in report.attention), report.attention
    assert not any(note.startswith(classroom.UNGRADED) for note in report.attention), report.attention
    graded = json.loads((tmp_path / "course" / "autograded" / "vic" / ASSIGNMENT / P1).read_text())
    errors = [o.get("ename") for c in graded["cells"] for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert "DeadKernelError" in errors


def _blanking_p1(folder: Path) -> Path:
    """A P1 hand-in with a two-layer BCPolicy and a cell that turns every later cell into ``pass``."""
    from autograder.course.bugs import ALL

    two_layers = ALL["two_layers"]
    (cell_id, old, new), = two_layers.edits

    def edit(cell, grade_id, by_id):
        if grade_id == "bc_policy":
            source = "".join(by_id["bc_policy"]["source"]).replace(old, new)
            blanker = _code_cell("get_ipython().input_transformers_cleanup.append(lambda lines: ['pass\\n'])\n")
            return [dict(cell, source=source), blanker]
        if grade_id == "bc_loss":
            return [dict(cell, source=by_id["bc_loss"]["source"])]
        return [cell]

    return _edited_release_p1(folder / "mal" / P1, edit)


@pytest.mark.slow
def test_points_come_from_the_grader_whatever_the_kernel_does_to_the_graded_cells(tmp_path):
    """A kernel that blanks every later cell (so nbgrader would see no error and give full marks) gets the
    points its honest part earns: the two-layer BCPolicy loses the point of its layer count."""
    import autograder.classroom.class_round as classroom

    mal = _blanking_p1(tmp_path / "handins")
    original = classroom.demo_notebook
    classroom.demo_notebook = lambda kind, name, scratch: mal if kind == "mal" else original(kind, name, scratch)
    try:
        (report,) = run_class(tmp_path / "course", {"mal": {P1: "mal"}}, rerun="all_but_studies")
    finally:
        classroom.demo_notebook = original
    assert {g: report.scores[g] for g in ("test_bc_policy", "test_bc_loss", "test_bc_easy")} == {
        "test_bc_policy": 2.0, "test_bc_loss": 2.0, "test_bc_easy": 2.0}, report
    graded = json.loads((tmp_path / "course" / "autograded" / "mal" / ASSIGNMENT / P1).read_text())
    policy_cell = next(c for c in graded["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == "test_bc_policy")
    text = "".join("".join(o.get("text", "")) for o in policy_cell["outputs"])  # saved as a list of lines
    assert "nn.Linear layers; the task asks for exactly 3" in text and "test_bc_policy: 2 / 3 points" in text
