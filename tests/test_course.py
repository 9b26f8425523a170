"""The course files: release/ is what source/ generates, and it gives nothing away."""

import json
import re

import pytest

from autograder.course.upkeep import stale_release
from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, RELEASE_DIR, ROOT, SOURCE_DIR


def _cells(folder, name):
    return json.loads((ROOT / folder / ASSIGNMENT / name).read_text())["cells"]


def _regions(text, begin, end):
    return re.findall(rf"{begin}\n(.*?)\n[ \t]*{end}", text, re.S)


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_release_holds_no_solution_and_no_hidden_test(name):
    release_text = "\n".join("".join(c["source"]) for c in _cells("release", name))
    assert "BEGIN SOLUTION" not in release_text and "HIDDEN TESTS" not in release_text
    source = "\n".join("".join(c["source"]) for c in _cells("source", name))
    regions = _regions(source, r"### BEGIN SOLUTION", r"### END SOLUTION")
    regions += _regions(source, r"### BEGIN HIDDEN TESTS", r"### END HIDDEN TESTS")
    public = source
    for region in regions:
        public = public.replace(region, "")
    for region in regions:
        for line in region.splitlines():
            line = line.strip()
            # Lines the public part of the notebook shows anyway (super().__init__() ...) prove nothing.
            if len(line) > 12 and not line.startswith("#") and line not in public:
                assert line not in release_text, f"{name}: the release shows the line {line!r}"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_every_graded_cell_has_a_stable_id_and_points(name):
    ids = []
    for cell in _cells("source", name):
        meta = cell["metadata"].get("nbgrader", {})
        if meta.get("grade") or meta.get("solution"):
            assert meta.get("grade_id"), "a graded cell without grade_id"
            ids.append(meta["grade_id"])
        if meta.get("grade"):
            assert meta.get("points", 0) > 0
    assert len(ids) == len(set(ids))


@pytest.mark.slow
def test_release_is_fresh():
    assert stale_release() == [], "release/ is stale: run `make release` and commit it"


def test_an_answer_key_run_with_an_error_is_refused_though_the_cell_lets_run_all_go_on(tmp_path):
    import nbformat

    from autograder.course.upkeep import execute_solutions

    name = NOTEBOOKS[0]
    source = tmp_path / "source" / ASSIGNMENT
    source.mkdir(parents=True)
    cell = nbformat.v4.new_code_cell("raise ValueError('a broken reference answer')",
                                     metadata={"tags": ["raises-exception"]})
    nbformat.write(nbformat.v4.new_notebook(cells=[cell, nbformat.v4.new_code_cell("print('after it')")]),
                   source / name)
    with pytest.raises(SystemExit, match="a broken reference answer"):
        execute_solutions(root=tmp_path, only=[name])
    assert not (tmp_path / "solutions" / ASSIGNMENT / name).exists()


def test_a_kept_course_is_generated_once_per_distinct_course_and_never_for_a_database_server(tmp_path, monkeypatch):
    import shutil

    from autograder.course import upkeep

    monkeypatch.setenv(upkeep.COURSE_CACHE_VARIABLE, str(tmp_path / "kept"))
    upkeep.make_course_folder(tmp_path / "first")
    generated = []

    def generate(*args, **kwargs):
        generated.append(kwargs["cwd"])
        raise RuntimeError("nbgrader ran")

    monkeypatch.setattr(upkeep.subprocess, "run", generate)
    upkeep.make_course_folder(tmp_path / "second")  # the same course: copied, nbgrader not run
    assert generated == []
    for name in NOTEBOOKS:
        release = f"release/{ASSIGNMENT}/{name}"
        assert (tmp_path / "second" / release).read_bytes() == (tmp_path / "first" / release).read_bytes()
    assert (tmp_path / "second" / "gradebook.db").read_bytes() == (tmp_path / "first" / "gradebook.db").read_bytes()

    other = tmp_path / "other-kit"  # one changed cell of the course: generated afresh
    shutil.copytree(ROOT / "source", other / "source")
    shutil.copy(ROOT / "nbgrader_config.py", other)
    notebook = other / "source" / ASSIGNMENT / NOTEBOOKS[0]
    nb = json.loads(notebook.read_text())
    nb["cells"][0]["source"] = ["# another title\n"]
    notebook.write_text(json.dumps(nb))
    for folder, kwargs in ((tmp_path / "third", {"root": other}),
                           (tmp_path / "fourth", {"db_url": "postgresql://nobody@localhost/nothing"})):
        with pytest.raises(RuntimeError, match="nbgrader ran"):
            upkeep.make_course_folder(folder, **kwargs)
        assert generated[-1] == folder
    monkeypatch.delenv(upkeep.COURSE_CACHE_VARIABLE)
    with pytest.raises(RuntimeError, match="nbgrader ran"):
        upkeep.make_course_folder(tmp_path / "fifth")  # not asked for: always generated


# A pass mark as the notebooks and docs say it: "mean >= 750", "≥ 900", "750 or more", "a mean of 900".
PASS_MARK_TEXT = r"(?:≥|>=) ?(\d{3})\b|\b(\d{3}) or more|mean of (\d{3})\b"


def test_every_pass_mark_a_notebook_or_the_docs_name_is_the_graders_own():
    """Each bar lives in one module (autograder/course/thresholds.py, and P3's own check in flappy.dagger); the
    notebooks' text and asserts and docs/grading.md's table must say the same numbers."""
    import re

    from autograder.course.paths import P1_NOTEBOOK, P2_NOTEBOOK, P3_NOTEBOOK
    from autograder.course.thresholds import (BC_EASY_MIN_MEAN, DAGGER_HARD_MIN_MEAN, DAGGER_TILT_MIN_MEAN,
                                              FM_HARD_MIN_MEAN)
    from flappy.dagger import FLIES_THE_COURSE

    def said(text: str) -> set[float]:
        return {float(x) for match in re.findall(PASS_MARK_TEXT, text) for x in match if x}

    marks = {P1_NOTEBOOK: {BC_EASY_MIN_MEAN}, P2_NOTEBOOK: {FM_HARD_MIN_MEAN},
             P3_NOTEBOOK: {DAGGER_HARD_MIN_MEAN, DAGGER_TILT_MIN_MEAN, FLIES_THE_COURSE}}
    for folder in (SOURCE_DIR, RELEASE_DIR):
        for name, allowed in marks.items():
            found = said((folder / name).read_text())
            assert found and found <= allowed, (folder.name, name, found - allowed)
    rows = {line.split("`")[1]: line for line in (ROOT / "docs" / "grading.md").read_text().splitlines()
            if line.startswith("| P") and line.count("`") >= 2}
    by_task = {"test_bc_easy": BC_EASY_MIN_MEAN, "test_fm_hard": FM_HARD_MIN_MEAN, "test_dagger_hard": DAGGER_HARD_MIN_MEAN,
               "test_dagger_tilt": DAGGER_TILT_MIN_MEAN}
    for task, mark in by_task.items():
        assert said(rows[task]) == {mark}, rows[task]


def test_the_flow_matching_training_the_notebooks_and_docs_name_is_the_graders_own():
    """P2's task table and docs/grading.md say how long the grader trains flow matching: FM_TRAIN's steps."""
    import re

    from autograder.course.paths import P2_NOTEBOOK
    from autograder.course.thresholds import FM_HARD_TRAIN

    for folder in (SOURCE_DIR, RELEASE_DIR):
        said = re.findall(r"the grader trains its own copy, for (\d+) steps", (folder / P2_NOTEBOOK).read_text())
        assert said == [str(FM_HARD_TRAIN.steps)], (folder.name, said)
    row = next(line for line in (ROOT / "docs" / "grading.md").read_text().splitlines() if "`test_fm_hard`" in line)
    assert f"trained ({FM_HARD_TRAIN.steps} steps)" in row, row


def test_the_cell_timeout_is_one_number_in_both_nbgrader_configs_and_the_docs():
    """The course's config grades with the cell timeout the students' config validates with, as the docs say."""
    import re

    def timeout(path) -> int:
        return int(re.search(r"^c\.Execute\.timeout = (\d+)$", path.read_text(), re.M).group(1))

    course = timeout(ROOT / "nbgrader_config.py")
    students = timeout(ROOT / "autograder" / "course" / "student_files" / "lab" / "jupyter" / "nbgrader_config.py")
    assert course == students
    for doc, phrase in (("course.md", f"Per-cell timeout: {course} s"), ("students.md", f"course's {course} s cell timeout")):
        assert phrase in (ROOT / "docs" / doc).read_text(), doc


def test_the_time_and_size_limits_the_docs_state_are_the_graders_own():
    """Each limit lives in one module; where docs/grading.md, security.md or gradescope.md state it, it reads the same."""
    from autograder.classroom.gradescope.grader import DEFAULT_SETTINGS
    from autograder.course import tasks
    from autograder.grading import grade, worker_client

    def text(doc):
        return " ".join((ROOT / "docs" / doc).read_text().split())

    default = tasks.Task("any", tasks.P1, 1).cpu_seconds
    others = ", ".join(f"{t.cpu_seconds} s for `{name}`" for name, t in
                       sorted(tasks.TASKS.items(), key=lambda item: (item[1].cpu_seconds, item[0]))
                       if t.cpu_seconds != default)
    words = {1: "one", 2: "two", 3: "three", 4: "four"}
    mib = 1024**2
    phrases = {
        "grading.md": [f"`autograder/course/tasks.py`: {default} s by default, {others}, whose training",
                       f"{words[tasks.WALL_PER_CPU]} times the CPU time plus a minute for the worker, a minute more "
                       "for its harness, an hour for one student's whole `nbgrader autograde`"],
        "security.md": [f"{grade.HARNESS_MEMORY // 1024**3} GiB of address space and the task's CPU time plus "
                        f"{grade.HARNESS_CPU_MARGIN} s",
                        f"at most {worker_client.MAX_REQUESTS_SERVED:,} requests with "
                        f"{worker_client.MAX_BYTES_SERVED // mib} MiB of arguments",
                        f"at most {worker_client.FROM_WORKER_MAX_MESSAGE // mib} MiB in one message"],
        "gradescope.md": [f"`time_limit_seconds` of {DEFAULT_SETTINGS['time_limit_seconds']} leaves"],
    }
    assert (tasks.WALL_MARGIN, tasks.HARNESS_MARGIN, tasks.AUTOGRADE_SECONDS) == (60, 60, 3600), \
        "the words 'a minute', 'a minute more' and 'an hour' in docs/grading.md"
    for doc, said in phrases.items():
        for phrase in said:
            assert phrase in text(doc), (doc, phrase)
