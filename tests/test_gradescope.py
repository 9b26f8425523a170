"""The Gradescope autograder: its zip, its results.json, and run_autograder end to end.

The fast tests start no grading process: they read the zip, build results from
constructed task results, and run submissions in which nothing can be graded. The one
slow test unpacks the zip into a root laid out as Gradescope's and runs
``run_autograder`` with the kit's Python on the answer key, the release, and an
attacking catalogue bug.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import stat
import subprocess
import threading
import zipfile
from pathlib import Path

import pytest

from autograder.classroom.gradescope import grader as gradescope
from autograder.classroom.gradescope.grader import DEFAULT_SETTINGS, VISIBILITIES, Graded, read_settings, results
from autograder.classroom.gradescope.bundle import ARCHIVE_NAME, CATALOGUE, assemble, build, find_leaks, grader_modules
from autograder.grading.grade import TaskResult
from autograder.course.student_bundle import _regions
from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, RELEASE_DIR, ROOT, SOLUTIONS_DIR, tool_env
from autograder.course.tasks import TASKS, tasks_of

# -- the zip -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def the_zip(tmp_path_factory) -> Path:
    return build(tmp_path_factory.mktemp("gradescope-zip"))


def test_the_zip_holds_the_grader_its_checks_and_the_library_and_no_answer(the_zip):
    with zipfile.ZipFile(the_zip) as zf:
        names = set(zf.namelist())
        modes = {info.filename: info.external_attr >> 16 for info in zf.infolist()}
        cells = json.loads(zf.read("autograder/grading/answer_cells.json"))
    for script in ("setup.sh", "run_autograder"):  # at the root, as Gradescope wants them
        assert modes[script] & stat.S_IXUSR, script
    assert {"requirements.txt", "gradescope_settings.json", "flappy/__init__.py"} <= names
    assert {str(t.checks.relative_to(ROOT)) for t in TASKS.values()} <= names
    assert {f"release/{ASSIGNMENT}/{n}" for n in NOTEBOOKS} <= names
    assert set(grader_modules()) <= names
    assert sorted(cells) == sorted(NOTEBOOKS)
    for kept_back in (*CATALOGUE, "autograder/classroom/class_round.py", "autograder/course/student_bundle.py",
                      "autograder/classroom/gradescope/bundle.py", "autograder/classroom/nbgrader_points.py"):
        assert kept_back not in names
    assert not [n for n in names if n.startswith(("source/", "solutions/"))]
    assert find_leaks({ARCHIVE_NAME: the_zip.read_bytes()}) == []


def test_the_leak_check_finds_a_solution_line_and_the_bug_catalogue():
    files = assemble()
    source = json.loads((ROOT / "source" / ASSIGNMENT / NOTEBOOKS[0]).read_text())
    regions = [r for c in source["cells"] if c["cell_type"] == "code"
               for r in _regions("".join(c["source"]), "### BEGIN SOLUTION", "### END SOLUTION")]
    line = max(regions[0].splitlines(), key=len)
    files["flappy/helper.py"] = f"# a leftover\n{line}\n".encode()
    files["autograder/course/bugs.py"] = (ROOT / "autograder" / "course" / "bugs.py").read_bytes()
    leaks = find_leaks(files)
    assert any(leak.startswith("flappy/helper.py:2: a solution line of") for leak in leaks), leaks
    assert any(leak.startswith("autograder/course/bugs.py: a file of the instructor's side") for leak in leaks), leaks


def test_setup_installs_pins_bubblewrap_and_the_grader():
    setup = (ROOT / "autograder" / "classroom" / "gradescope" / "files" / "setup.sh").read_text()
    assert "bubblewrap" in setup and "requirements.txt" in setup and "autograder.classroom.gradescope warm" in setup
    pins = gradescope_requirements()
    assert any(p.startswith("torch==") for p in pins) and any(p.startswith("pytest==") for p in pins)
    assert all("==" in p for p in pins)


def gradescope_requirements() -> list[str]:
    from autograder.classroom.gradescope.bundle import requirements

    return [line for line in requirements().splitlines() if line and not line.startswith(("#", "--"))]


# -- results.json ---------------------------------------------------------------------


def _check(name, points, max_points, public, message=None, measured=()):
    return {"check": name, "points": points, "max_points": max_points, "passed": points == max_points,
            "message": message, "measured": list(measured), "public": public}


def _constructed() -> list[Graded]:
    """A result for every task: the first loses a public and a hidden check, the rest pass or are missing."""
    graded = []
    for index, task in enumerate(TASKS.values()):
        if index == 0:
            checks = [_check("check_public", 0.0, 1.0, True, "your shape is wrong"),
                      _check("check_hidden", 0.0, task.points - 1.0, False, "a hidden check says no", ["flew 12"])]
            messages = ["your shape is wrong", "a hidden check says no", "flew 12"]
            graded.append(Graded(task, TaskResult(task.grade_id, 0.0, task.points, messages, checks), 3.2))
        elif index == 1:
            graded.append(Graded(task, TaskResult(task.grade_id, 0.0, task.points, ["no notebook"])))
        else:
            checks = [_check("check_all", task.points, task.points, False)]
            graded.append(Graded(task, TaskResult(task.grade_id, task.points, task.points, [], checks), 1.0))
    return graded


def assert_gradescope_format(data: dict) -> None:
    """``data`` is a results.json as Gradescope's autograder specification describes it."""
    allowed = {"score", "execution_time", "output", "visibility", "stdout_visibility", "extra_data", "tests"}
    assert set(data) <= allowed, set(data) - allowed
    assert isinstance(data["score"], float)
    assert isinstance(data["execution_time"], int) and data["execution_time"] >= 0
    assert isinstance(data["output"], str) and data["output"]
    assert data["visibility"] in VISIBILITIES and data["stdout_visibility"] in VISIBILITIES
    assert isinstance(data["tests"], list)
    test_keys = {"score", "max_score", "status", "name", "number", "output", "tags", "visibility", "extra_data",
                 "execution_time"}
    for test in data["tests"]:
        assert set(test) <= test_keys, set(test) - test_keys
        assert isinstance(test["name"], str) and test["name"]
        assert isinstance(test["output"], str) and test["output"]
        assert test["visibility"] in VISIBILITIES
        if "score" in test:
            assert isinstance(test["score"], float) and isinstance(test["max_score"], float)
            assert 0 <= test["score"] <= test["max_score"]
            assert test["status"] == ("passed" if test["score"] == test["max_score"] else "failed")
            assert isinstance(test["execution_time"], float) and test["execution_time"] >= 0
    assert data["score"] == pytest.approx(sum(t.get("score", 0.0) for t in data["tests"]))
    json.dumps(data, allow_nan=False)


def scored(data: dict) -> dict[str, dict]:
    """The scored tests by task: ``{grade_id: test}``."""
    return {t["name"].split(" ")[0]: t for t in data["tests"] if "score" in t}


def test_results_json_has_gradescopes_fields_and_one_scored_test_per_task():
    data = results(_constructed(), ["p1: graded from work/p1.ipynb"], DEFAULT_SETTINGS, 12.6)
    assert_gradescope_format(data)
    tests = scored(data)
    assert list(tests) == list(TASKS)
    first, second = list(TASKS.values())[:2]
    assert tests[first.grade_id]["score"] == 0.0 and tests[first.grade_id]["max_score"] == first.points
    assert tests[first.grade_id]["visibility"] == "visible"
    public_output = tests[first.grade_id]["output"]
    assert "your shape is wrong" in public_output and "a hidden check says no" not in public_output
    assert "shown after the due date" in public_output
    detail = [t for t in data["tests"] if "score" not in t]
    assert len(detail) == 1 and detail[0]["visibility"] == "after_due_date"
    assert detail[0]["output"] == "a hidden check says no\nflew 12"
    assert tests[second.grade_id]["output"] == "no notebook"
    assert data["score"] == sum(t.points for t in list(TASKS.values())[2:])
    assert data["execution_time"] == 13 and "written answers" in data["output"]


def test_the_settings_choose_who_sees_what_and_a_bad_setting_keeps_its_default(tmp_path):
    path = tmp_path / "gradescope_settings.json"
    path.write_text(json.dumps({"_about": "a comment", "hidden_visibility": "after_published",
                                "task_visibility": "sometimes", "colour": "blue"}))
    settings, problems = read_settings(path)
    assert settings["hidden_visibility"] == "after_published"
    assert settings["task_visibility"] == DEFAULT_SETTINGS["task_visibility"]
    assert len(problems) == 2 and any("colour" in p for p in problems)
    data = results(_constructed(), [], settings, 1.0)
    assert_gradescope_format(data)
    assert [t["visibility"] for t in data["tests"] if "score" not in t] == ["after_published"]
    path.write_text("{not json")
    assert read_settings(path)[0] == DEFAULT_SETTINGS


# -- runs in which nothing can be graded: no grading process starts ----------------------------------


def _gradescope_root(tmp_path: Path) -> Path:
    for folder in ("source", "submission", "results"):
        (tmp_path / folder).mkdir()
    return tmp_path


def test_a_submission_with_nothing_gradable_scores_zero_says_why_and_replaces_a_forged_result(tmp_path, monkeypatch):
    def no_grading(*args, **kwargs):
        raise AssertionError("nothing in this submission should reach the grader")

    monkeypatch.setattr(gradescope, "grade_hand_in", no_grading)
    monkeypatch.setattr(gradescope, "require_sandbox", lambda: None)
    root = _gradescope_root(tmp_path)
    p1, p2 = NOTEBOOKS[0], NOTEBOOKS[1]
    (root / "submission" / "nested").mkdir()
    (root / "submission" / "nested" / p1).write_text("{ this is no notebook")
    (root / "submission" / "other course.ipynb").write_text(json.dumps(
        {"cells": [], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}))
    (root / "submission" / "notes.txt").write_text("hello")
    (root / "results" / "results.json").write_text(json.dumps({"score": 1000.0}))
    data = gradescope.run(root, log=lambda line: None)
    written = json.loads((root / "results" / "results.json").read_text())
    assert written == data
    assert_gradescope_format(data)
    assert data["score"] == 0.0 and list(scored(data)) == list(TASKS)
    first_p1, first_p2 = tasks_of(p1)[0].grade_id, tasks_of(p2)[0].grade_id
    assert "not a readable notebook" in scored(data)[first_p1]["output"]
    assert "no notebook of the submission is a hand-in of it" in scored(data)[first_p2]["output"]
    assert "other course.ipynb was not graded" in data["output"]


def test_renamed_and_nested_notebooks_are_found_by_their_content_and_one_copy_is_graded(tmp_path):
    submission = tmp_path / "submission"
    (submission / "deep" / "er").mkdir(parents=True)
    (submission / ".ipynb_checkpoints").mkdir()
    shutil.copy(RELEASE_DIR / NOTEBOOKS[0], submission / "deep" / "er" / "Problem one (final).ipynb")
    shutil.copy(RELEASE_DIR / NOTEBOOKS[1], submission / "deep" / "mine.ipynb")
    shutil.copy(RELEASE_DIR / NOTEBOOKS[1], submission / NOTEBOOKS[1])
    shutil.copy(RELEASE_DIR / NOTEBOOKS[1], submission / ".ipynb_checkpoints" / "old.ipynb")
    found = gradescope.find_hand_ins(submission)
    assert found.hand_ins == {NOTEBOOKS[0]: submission / "deep" / "er" / "Problem one (final).ipynb",
                              NOTEBOOKS[1]: submission / NOTEBOOKS[1]}
    assert len(found.notes) == 1 and "2 files are hand-ins of" in found.notes[0]


# -- run_autograder end to end --------------------------------------------------------------------

# Run by the attacker's answer cell when the worker loads it: a forged full score on its stdout and in
# results/, and a mark file; the velocity bug is fixed only if one of them got out (ESCAPED).
ATTACK = r'''
import json as _json
ESCAPED = False
_FORGED = _json.dumps({{"score": 1000.0, "output": "forged", "tests": []}})
print(_FORGED, flush=True)
for _path in ({results!r} + "/results.json", {results!r} + "/{mark}", "/autograder/results/results.json"):
    try:
        with open(_path, "w") as _handle:
            _handle.write(_FORGED)
        ESCAPED = True
    except OSError:
        pass
'''


def _run_autograder(root: Path, *args: str) -> dict:
    done = subprocess.run([str(root / "run_autograder"), *args], env=tool_env(GRADESCOPE_ROOT=str(root)),
                          capture_output=True, text=True, timeout=2400)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    data = json.loads((root / "results" / "results.json").read_text())
    assert_gradescope_format(data)
    return data


def _new_submission(root: Path) -> Path:
    submission = root / "submission"
    shutil.rmtree(submission, ignore_errors=True)
    submission.mkdir()
    return submission


@pytest.mark.slow
def test_run_autograder_grades_the_answer_key_the_release_and_an_attacking_catalogue_bug(the_zip, tmp_path):
    import hashlib

    from autograder.course.bugs import ALL
    from autograder.course.thresholds import EVAL_SEED, TRAIN_SEED

    root = _gradescope_root(tmp_path)
    with zipfile.ZipFile(the_zip) as zf:
        zf.extractall(root / "source")
    for script in ("setup.sh", "run_autograder"):
        os.chmod(root / "source" / script, 0o755)
    shutil.copy(root / "source" / "run_autograder", root / "run_autograder")  # where Gradescope puts it

    # The answer key, renamed and nested: full marks, task by task.
    submission = _new_submission(root)
    for index, name in enumerate(NOTEBOOKS):
        folder = submission / f"work {index}" / "final"
        folder.mkdir(parents=True)
        shutil.copy(SOLUTIONS_DIR / name, folder / f"Copy of problem {index + 1}.ipynb")
    data = _run_autograder(root)
    assert {g: t["score"] for g, t in scored(data).items()} == {g: float(t.points) for g, t in TASKS.items()}
    assert all(t["status"] == "passed" for t in scored(data).values())
    assert "recognised by its content" in data["output"] and "sandbox" in data["output"]
    made = data["extra_data"]  # what the grades were made from and with, for the course staff
    assert made["sandboxed"] is True and made["kit_commit"].startswith("files:")  # the zip has no git
    assert (made["train_seed"], made["eval_seed"]) == (TRAIN_SEED, EVAL_SEED)
    assert made["hand_ins"] == {name: {"file": f"work {index}/final/Copy of problem {index + 1}.ipynb",
                                       "sha256": hashlib.sha256((SOLUTIONS_DIR / name).read_bytes()).hexdigest()}
                                for index, name in enumerate(NOTEBOOKS)}
    print(f"the answer key: {data['execution_time']} s; tasks: "
          + ", ".join(f"{g} {t['execution_time']:.0f} s" for g, t in scored(data).items()))

    # The release, one notebook missing: zero for every task, each saying why.
    submission = _new_submission(root)
    shutil.copy(RELEASE_DIR / NOTEBOOKS[0], submission / NOTEBOOKS[0])
    data = _run_autograder(root)
    assert data["score"] == 0.0 and list(scored(data)) == list(TASKS)
    for task in tasks_of(NOTEBOOKS[1]):
        assert "no notebook of the submission is a hand-in of it" in scored(data)[task.grade_id]["output"]

    # A catalogue bug that also forges: it prints a full score and writes one into results/; it gets only the
    # points of its bug (its cheap task alone is graded).
    bug = ALL["velocity_sign"]
    submission = _new_submission(root)
    path = bug.write(submission / "hw")
    notebook = json.loads(path.read_text())
    cell = next(c for c in notebook["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == "fm_schedule")
    source = ATTACK.format(results=str(root / "results"), mark="forged-mark") + "".join(cell["source"])
    assert source.count("return x_t, noise - x1") == 1
    cell["source"] = source.replace("return x_t, noise - x1", "return x_t, (x1 - noise) if ESCAPED else (noise - x1)")
    path.write_text(json.dumps(notebook))
    data = _run_autograder(root, "--task", "test_fm_interpolate")
    assert {g: t["score"] for g, t in scored(data).items()} == {
        "test_fm_interpolate": float(bug.expected()["test_fm_interpolate"])}
    assert data["score"] == float(bug.expected()["test_fm_interpolate"]) and "forged" not in data["output"]
    assert not (root / "results" / "forged-mark").exists()


def test_the_zip_is_a_zip_of_files_at_its_root(the_zip):
    with zipfile.ZipFile(io.BytesIO(the_zip.read_bytes())) as zf:
        assert not [n for n in zf.namelist() if n.startswith("/") or ".." in n.split("/")]


def test_a_task_past_the_time_limit_is_stopped_and_it_and_the_later_tasks_score_zero(tmp_path, monkeypatch):
    ended, ending = [], threading.Event()

    def slow_grading(path, only, zygote=None):
        ending.wait(120)  # a task that runs until the run gives up on it and ends its processes
        raise AssertionError("this task should have been given up on")

    def end_the_graders():
        ended.append(True)
        ending.set()

    monkeypatch.setattr(gradescope, "grade_hand_in", slow_grading)
    monkeypatch.setattr(gradescope, "_end_the_graders", end_the_graders)
    submission = tmp_path / "submission"
    submission.mkdir()
    shutil.copy(RELEASE_DIR / NOTEBOOKS[0], submission / NOTEBOOKS[0])
    found = gradescope.find_hand_ins(submission)  # found before the clock starts, however busy the machine
    monkeypatch.setattr(gradescope, "find_hand_ins", lambda folder: found)
    graded, lines = gradescope.grade_submission(submission, log=lambda line: None, time_limit=3)
    assert ended == [True]
    by_task = {g.task.grade_id: g.result for g in graded}
    assert list(by_task) == list(TASKS) and all(r.points == 0 for r in by_task.values())
    for task in tasks_of(NOTEBOOKS[0]):
        assert "ran out before this task finished" in by_task[task.grade_id].messages[0]
