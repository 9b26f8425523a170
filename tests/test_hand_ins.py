"""Hand-ins the grader cannot grade, named as such: one line about the student's file, before any process starts.

"your code raised" is for the student's own code only: a missing file, a file that is
not a notebook, a notebook of another course and a deleted answer cell each say what
they are and what to do.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from autograder.grading import grade
from autograder.grading import sandbox
from autograder.__main__ import main
from autograder.grading.grade import grade_notebook
from autograder.course.paths import P1_NOTEBOOK as P1
from autograder.course.paths import P2_NOTEBOOK as P2
from autograder.course.paths import SOURCE_DIR, tool_env
from flappy.notebook_loader import MissingAnswer, notebook_module, parse_notebook


def _not_json(folder):
    path = folder / P2
    path.write_text("{ this is not JSON")
    return path


def _not_a_notebook(folder):
    path = folder / P2
    path.write_text(json.dumps(["a list", "not a notebook"]))
    return path


def _not_utf8(folder):
    path = folder / P2
    path.write_bytes(b"\xff\xfe\x00binary")
    return path


def _another_course(folder):
    path = folder / P2  # the course's file name, another notebook's cells (Problem 1's here)
    path.write_bytes((SOURCE_DIR / P1).read_bytes())
    return path


def _no_nbgrader_cells(folder):
    path = folder / P2
    path.write_text(json.dumps({"cells": [{"cell_type": "code", "metadata": {}, "source": "x = 1"}],
                                "metadata": {}, "nbformat": 4, "nbformat_minor": 5}))
    return path


HAND_INS = {
    "missing": (lambda folder: folder / "nowhere" / P2, "no notebook at", "check the path"),
    "not JSON": (_not_json, "is not a readable notebook (invalid JSON", "released notebook"),
    "not a notebook": (_not_a_notebook, "is JSON but not a notebook", "released notebook"),
    "not UTF-8": (_not_utf8, "is not a readable notebook (not UTF-8", "released notebook"),
    "another course": (_another_course, "has none of the answer cells of this course's", "hand in the course's"),
    "no answer cells": (_no_nbgrader_cells, "has none of the answer cells of this course's", "hand in the course's"),
}


@pytest.fixture
def no_process_may_start(monkeypatch):
    """Every process the grader would start, recorded; sandbox checks skipped, so none is expected at all."""
    started = []
    monkeypatch.setenv(sandbox.UNSANDBOXED, "1")
    monkeypatch.setattr(subprocess, "Popen", lambda *args, **kwargs: started.append(args) or 1 / 0)
    monkeypatch.setattr(grade, "_run_checks", lambda *args: started.append(args) or 1 / 0)
    return started


@pytest.mark.parametrize("kind", HAND_INS)
def test_an_ungradable_hand_in_is_one_line_about_the_file_and_starts_nothing(kind, tmp_path, capsys,
                                                                             no_process_may_start):
    make, problem, fix = HAND_INS[kind]
    path = make(tmp_path)
    assert main([str(path), "--json"]) != 0
    out, err = capsys.readouterr()
    assert no_process_may_start == []
    (line,) = err.splitlines()
    assert line.startswith("error: ") and str(path) in line and problem in line and fix in line, line
    assert "your code raised" not in line and "worker-" not in line
    assert json.loads(out.splitlines()[-1])["notebooks"] == {}


def test_the_command_line_exits_non_zero_with_that_line(tmp_path):
    path = _not_json(tmp_path)
    done = subprocess.run([sys.executable, "-m", "autograder", str(path)], capture_output=True, text=True,
                          env=tool_env())
    assert done.returncode != 0 and done.stdout == ""
    (line,) = done.stderr.splitlines()
    assert str(path) in line and "invalid JSON" in line


def test_a_missing_hand_in_does_not_stop_the_others(tmp_path, capsys, monkeypatch):
    from autograder.grading.grade import TaskResult

    graded = []
    monkeypatch.setattr(grade, "_run_checks", lambda task, path, zygote=None: graded.append(path) or TaskResult(
        task.grade_id, task.points, task.points))
    present = SOURCE_DIR / P2
    assert main([str(tmp_path / P2), str(present), "--task", "test_fm_sample"]) != 0
    out, err = capsys.readouterr()
    # one hand-in graded: its repaired copy, named as the course's notebook
    assert [path.name for path in graded] == [present.name] and f"{present}: 4 / 4" in out
    assert len(err.splitlines()) == 1 and str(tmp_path / P2) in err


COURSE_CELLS = {"fm_schedule": ["FlowMatchingSchedule"], "fm_loss": ["flow_matching_loss"]}


def _without(cell_id: str, rename: tuple[str, str] | None = None) -> dict:
    notebook = json.loads((SOURCE_DIR / P2).read_text())
    cells = notebook["cells"]
    if rename:
        for cell in cells:
            if cell["metadata"].get("nbgrader", {}).get("grade_id") == cell_id:
                cell["source"] = "".join(cell["source"]).replace(*rename)
    else:
        notebook["cells"] = [c for c in cells if c["metadata"].get("nbgrader", {}).get("grade_id") != cell_id]
    return parse_notebook(json.dumps(notebook), P2)


def test_a_name_without_its_cell_says_which_cell_and_what_to_do():
    module = notebook_module(_without("fm_schedule"), P2, strict=False, course_cells=COURSE_CELLS)
    with pytest.raises(MissingAnswer) as missing:
        module.FlowMatchingSchedule
    assert missing.value.student_description == (
        "the answer cell defining FlowMatchingSchedule is missing from p2_flow_matching.ipynb: copy cell "
        "fm_schedule back from the released notebook, fill it in again and hand that in")
    assert callable(module.flow_matching_loss)
    renamed = notebook_module(_without("fm_schedule", ("class FlowMatchingSchedule", "class Schedule")), P2,
                              strict=False, course_cells=COURSE_CELLS)
    with pytest.raises(MissingAnswer, match="does not define FlowMatchingSchedule: its answer cell fm_schedule"):
        renamed.FlowMatchingSchedule
    with pytest.raises(AttributeError, match="defines no helper"):
        renamed.helper


def test_a_deleted_answer_cell_is_named_and_costs_only_the_tasks_that_need_it(tmp_path):
    path = tmp_path / P2
    notebook = json.loads((SOURCE_DIR / P2).read_text())
    notebook["cells"] = [c for c in notebook["cells"]
                         if c["metadata"].get("nbgrader", {}).get("grade_id") != "fm_schedule"]
    path.write_text(json.dumps(notebook))
    results = grade_notebook(path, ["test_fm_sample", "test_fm_loss"])
    assert {g: r.points for g, r in results.items()} == {"test_fm_sample": 0, "test_fm_loss": 3}
    assert results["test_fm_sample"].messages == [
        "the answer cell defining FlowMatchingSchedule is missing from p2_flow_matching.ipynb: copy cell "
        "fm_schedule back from the released notebook, fill it in again and hand that in"]
