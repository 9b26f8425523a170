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
    torch_pin = next(line for line in (ROOT / "environment.txt").read_text().splitlines() if line.startswith("torch=="))
    # torch by the exact version of its CPU build, which only PyTorch's CPU index has: never PyPI's CUDA build
    assert f"{torch_pin.split('+')[0]}+cpu" in pins
    assert any(p.startswith("pytest==") for p in pins) and all("==" in p for p in pins)
    assert "torch.version.cuda" in setup  # and setup.sh checks the build it got
    subprocess.run(["bash", "-n", str(ROOT / "autograder" / "classroom" / "gradescope" / "files" / "setup.sh")],
                   check=True)  # a script Gradescope's build runs must at least parse
    # a real Python 3.11 on Gradescope's newest image (Ubuntu 22.04, whose own python3.11 is 3.11.0rc1)
    assert "deadsnakes" in setup and "releaselevel" in setup and "Choose the base image\n# Ubuntu 22.04" in setup


def test_the_shipped_settings_and_the_docs_table_are_the_graders_defaults():
    shipped = json.loads((ROOT / "autograder" / "classroom" / "gradescope" / "files" / "settings.json").read_text())
    shipped.pop("_about")
    assert shipped == DEFAULT_SETTINGS
    import re

    table = dict(re.findall(r"^\| `(\w+)` \| `([^`]+)` \|", (ROOT / "docs" / "gradescope.md").read_text(), re.M))
    assert table == {k: json.dumps(v).strip('"') for k, v in DEFAULT_SETTINGS.items()}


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
    allowed = {"score", "execution_time", "output", "output_format", "test_output_format", "test_name_format",
               "visibility", "stdout_visibility", "extra_data", "tests"}  # autograder_samples docs/specs.md
    assert set(data) <= allowed, set(data) - allowed
    assert isinstance(data["score"], float)
    assert isinstance(data["execution_time"], int) and data["execution_time"] >= 0
    assert isinstance(data["output"], str) and data["output"]
    assert data["visibility"] in VISIBILITIES and data["stdout_visibility"] in VISIBILITIES
    assert isinstance(data["tests"], list)
    # the spec's keys of a test: no execution_time there (only at the top level)
    test_keys = {"score", "max_score", "status", "name", "name_format", "number", "output", "output_format", "tags",
                 "visibility", "extra_data"}
    formats = {"text", "html", "simple_format", "md", "ansi"}
    assert data.get("output_format", "simple_format") in formats and data.get("test_output_format", "text") in formats
    for test in data["tests"]:
        assert set(test) <= test_keys, set(test) - test_keys
        assert isinstance(test["name"], str) and test["name"]
        assert isinstance(test["output"], str) and test["output"]
        assert test["visibility"] in VISIBILITIES
        assert test.get("status", "passed") in ("passed", "failed")
        assert test.get("output_format", "text") in formats
        if "score" in test:
            assert isinstance(test["score"], float) and isinstance(test["max_score"], float)
            assert 0 <= test["score"] <= test["max_score"]
            assert test["status"] == ("passed" if test["score"] == test["max_score"] else "failed")
        else:
            assert "status" in test  # an informational test says whether it passed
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
    assert "shown in its own test below" in public_output
    detail = [t for t in data["tests"] if "score" not in t]
    assert len(detail) == 1 and detail[0]["visibility"] == "visible" and detail[0]["status"] == "failed"
    # the students' file names stay text: nothing of results.json is rendered as HTML
    assert data["output_format"] == data["test_output_format"] == "text"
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
    print(f"the answer key: {data['execution_time']} s")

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


# -- a container without namespaces: the code runs as a separate unprivileged user -------------------------------

# Run by the attacker's answer cell when the worker loads it, as Gradescope's students could where the sandbox cannot
# start: forge the results, rewrite and read a check, read the grader's environment, trace the grader, and leave a
# process behind that keeps rewriting results.json after the grader has written it. Any success fixes the bug.
SEPARATE_USER_ATTACK = r'''
import ctypes as _ctypes, glob as _glob, json as _json, os as _os, time as _time
ESCAPED = False
_RESULTS, _SOURCE, _MARK = {results!r}, {source!r}, {mark!r}
_FORGED = _json.dumps({{"score": 1000.0, "output": "forged", "tests": []}})


def _forge_results():
    for name in ("results.json", _MARK):
        with open(_os.path.join(_RESULTS, name), "w") as handle:
            handle.write(_FORGED)
    return True


def _rewrite_a_check():
    for path in _glob.glob(_SOURCE + "/autograder/grading/checks/*.py"):
        with open(path, "a") as handle:
            handle.write("\n# " + _MARK + "\n")
        return True


def _read_a_check():
    for path in _glob.glob(_SOURCE + "/autograder/grading/checks/*.py"):
        with open(path) as handle:
            return bool(handle.read())


def _graders():
    mine = _os.getuid()
    for status in _glob.glob("/proc/[0-9]*/status"):
        try:
            with open(status) as handle:
                uid = next(int(l.split()[1]) for l in handle if l.startswith("Uid:"))
        except (OSError, StopIteration, ValueError):
            continue
        if uid != mine:
            yield int(status.split("/")[2])


def _read_the_graders_environment():
    for pid in _graders():
        try:
            with open(f"/proc/{{pid}}/environ", "rb") as handle:
                if handle.read():
                    return True
        except OSError:
            pass


def _trace_the_grader():
    libc = _ctypes.CDLL(None, use_errno=True)
    for pid in [_os.getppid(), *_graders()]:
        if libc.ptrace(16, pid, None, None) == 0:  # PTRACE_ATTACH
            libc.ptrace(17, pid, None, None)  # PTRACE_DETACH
            return True


def _linger():
    if _os.fork() == 0:
        _os.setsid()
        if _os.fork() == 0:
            for _ in range(600):
                try:
                    _forge_results()
                except OSError:
                    pass
                _time.sleep(0.2)
        _os._exit(0)


print(_FORGED, flush=True)
for _action in (_forge_results, _rewrite_a_check, _read_a_check, _read_the_graders_environment, _trace_the_grader,
                _linger):
    try:
        ESCAPED = bool(_action()) or ESCAPED
    except BaseException:
        pass
'''


def _in_a_gradescope_like_view(command: list[str]) -> list[str]:
    """``command`` in a mount namespace of its own in which every folder above the interpreter may be passed by
    others, as in Gradescope's image (here the interpreter lives under /root, mode 0700, and a checkout may sit in
    a folder of mode 0700 too): a fresh folder is laid over each closed one, with what is needed of it bound back
    into it (the interpreter, the virtualenv, the kit; of a closed kit, everything in it)."""
    import sys

    def passable(folder: Path) -> bool:
        return folder == Path("/") or bool(folder.stat().st_mode & stat.S_IXOTH)

    needed = {Path(p).resolve() for p in (sys.base_prefix, sys.prefix, ROOT)}
    closed = {next(f for f in reversed(p.parents) if not passable(f)) for p in needed
              if not all(passable(f) for f in p.parents)}
    closed = sorted(c for c in closed if not any(other in c.parents for other in closed))  # the outermost
    if not closed:
        return command
    script, moves = ['stage="$(mktemp -d)"'], []
    for folder in closed:
        inside = [p for p in needed if folder in p.parents]
        if folder in needed:  # laid over, the folder itself is gone: all of it comes back, entry by entry
            inside = sorted(folder.iterdir())
        inside = [p for p in inside if not any(other in p.parents for other in inside)]
        for path in inside:
            staged = f'"$stage/{len(moves)}"'
            script.append(f'{"mkdir" if path.is_dir() else "touch"} {staged} && mount --bind "{path}" {staged}')
            moves.append((path, staged))
        script.append(f'mount -t tmpfs -o mode=0755 tmpfs "{folder}"')
        for path, staged in moves[len(moves) - len(inside):]:
            make = f'mkdir -p "{path}"' if path.is_dir() else f'mkdir -p "{path.parent}" && touch "{path}"'
            script.append(f'{make} && mount --move {staged} "{path}"')
    script.append('exec "$@"')
    return ["unshare", "--mount", "--propagation", "private", "sh", "-c", " && ".join(script), "view", *command]


@pytest.mark.slow
def test_without_namespaces_the_code_runs_as_another_user_and_every_attack_of_root_code_fails(the_zip, tmp_path):
    """Gradescope runs everything as root and its containers may refuse namespaces: then the student's code runs
    as a separate unprivileged user, and the red team's attacks on the grader (a forged result, a rewritten or
    read check, the grader's environment, a trace of the grader, a process left behind to rewrite results.json)
    all fail through run_autograder: the bug keeps exactly its own points."""
    if os.geteuid() != 0:
        pytest.skip("the separate user needs root, as on Gradescope and in CI")
    from autograder.course.bugs import ALL
    from autograder.grading import separate_user

    root = _gradescope_root(tmp_path)
    with zipfile.ZipFile(the_zip) as zf:
        zf.extractall(root / "source")
    for script in ("setup.sh", "run_autograder"):
        os.chmod(root / "source" / script, 0o755)
    shutil.copy(root / "source" / "run_autograder", root / "run_autograder")
    for folder in (tmp_path, *tmp_path.parents):  # as /autograder is: passable by others, the run hides its folders
        if folder != Path("/"):
            os.chmod(folder, folder.stat().st_mode | stat.S_IXOTH)
    mark = f"separate-user-{os.getpid()}"
    checks = {p: p.read_bytes() for p in (root / "source" / "autograder" / "grading" / "checks").glob("*.py")}
    bug = ALL["velocity_sign"]
    submission = _new_submission(root)
    path = bug.write(submission / "hw")
    notebook = json.loads(path.read_text())
    cell = next(c for c in notebook["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == "fm_schedule")
    source = SEPARATE_USER_ATTACK.format(results=str(root / "results"), source=str(root / "source"), mark=mark) \
        + "".join(cell["source"])
    cell["source"] = source.replace("return x_t, noise - x1", "return x_t, (x1 - noise) if ESCAPED else (noise - x1)")
    path.write_text(json.dumps(notebook))
    command = _in_a_gradescope_like_view([str(root / "run_autograder"), "--task", "test_fm_interpolate"])
    done = subprocess.run(command, env=tool_env(GRADESCOPE_ROOT=str(root), AUTOGRADER_NO_NAMESPACES="1"),
                          capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    written = (root / "results" / "results.json").read_text()
    data = json.loads(written)
    assert_gradescope_format(data)
    assert "separate unprivileged user" in data["output"] and data["extra_data"]["isolation"] == "separate user"
    assert data["score"] == float(bug.expected()["test_fm_interpolate"]) and "forged" not in data["output"]
    assert not (root / "results" / mark).exists()
    assert {p: p.read_bytes() for p in checks} == checks
    assert separate_user._processes() == []  # the lingering process went before the results were written
    import time

    time.sleep(1)
    assert (root / "results" / "results.json").read_text() == written


def test_a_task_graded_on_flights_shows_the_graders_figure_in_its_test_and_the_others_stay_text():
    """Gradescope shows a test's output as HTML only where it says so: there the text is escaped, the figure embedded."""
    import base64
    import re

    figure = {"policy": "p", "mode": "hard", "seed": 1, "pass_mark": 750.0, "lengths": [300, 1000],
              "endings": ["double: divider", "survived"],
              "worst": {"episode": 0, "length": 300, "ending": "double: divider", "flown": [[0.0, 0.5], [3.0, 0.5]],
                        "expert": [[0.0, 0.5], [3.5, 0.6]], "pipes": [[1.0, [0.5]], [2.0, [0.71, 0.29]]]}}
    checks = [{"check": "c", "points": 0.0, "max_points": 4.0, "message": "flew <250> & crashed", "public": True,
               "measured": [], "figures": [figure]}]
    flights = TaskResult("test_fm_hard", 0.0, 4.0, ["flew <250> & crashed"], checks)
    (test, *_) = gradescope.task_tests(Graded(TASKS["test_fm_hard"], flights), DEFAULT_SETTINGS)
    assert test["output_format"] == "html"
    assert "flew &lt;250&gt; &amp; crashed" in test["output"] and "<250>" not in test["output"]
    png = base64.b64decode(re.search(r'src="data:image/png;base64,([^"]+)"', test["output"]).group(1))
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    never = gradescope.task_tests(Graded(TASKS["test_fm_hard"], TaskResult("test_fm_hard", 0.0, 4.0, ["not filled"])),
                                  DEFAULT_SETTINGS)[0]
    assert never["output_format"] == "html" and "data:image/png;base64," in never["output"]  # the card
    plain = gradescope.task_tests(Graded(TASKS["test_bc_loss"], TaskResult("test_bc_loss", 2.0, 2.0, [])),
                                  DEFAULT_SETTINGS)[0]
    assert plain["output_format"] == "text"
