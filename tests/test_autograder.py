"""The grader: right points, reproducible, explained, and robust to bad submissions."""

import dataclasses
import json
import subprocess
import sys

import pytest

from autograder.course.bugs import ALL, BUGS, CORRECT_VARIANTS
from autograder.grading.grade import grade_notebook
from autograder.grading.wire import GradingReport, NotebookReport
from autograder.course.paths import P1_NOTEBOOK as P1
from autograder.course.paths import P2_NOTEBOOK as P2
from autograder.course.paths import NOTEBOOKS
from autograder.course.paths import RELEASE_DIR as RELEASE
from autograder.course.paths import SOURCE_DIR as SOURCE
from autograder.course.paths import tool_env
from autograder.course.tasks import TASKS, tasks_of

QUICK = ["test_fm_interpolate", "test_fm_sample", "test_fm_loss", "test_bc_policy", "test_bc_loss", "test_dagger_label",
         "test_dagger_aggregate", "test_dagger_iteration"]


def test_task_points_match_the_notebook_cells():
    for name in NOTEBOOKS:
        cells = json.loads((SOURCE / name).read_text())["cells"]
        graded = {c["metadata"]["nbgrader"]["grade_id"]: c["metadata"]["nbgrader"]["points"]
                  for c in cells if c["metadata"].get("nbgrader", {}).get("grade") and c["cell_type"] == "code"}
        assert graded == {t.grade_id: t.points for t in tasks_of(name)}
        for grade_id in graded:
            source = next("".join(c["source"]) for c in cells if c["metadata"]["nbgrader"].get("grade_id") == grade_id)
            assert f'check("{grade_id}")' in source, "a hidden cell shows one call into the grader"


def test_check_points_add_up_to_the_task_points():
    import importlib

    for task in TASKS.values():
        module = importlib.import_module(f"autograder.grading.checks.{task.grade_id.removeprefix('test_')}")
        checks = [value for name, value in vars(module).items() if name.startswith("check_") and callable(value)]
        points = [float(mark.args[0]) for check in checks for mark in getattr(check, "pytestmark", [])
                  if mark.name == "points"] + [float(check.points) for check in checks if hasattr(check, "points")]
        assert sum(points) == task.points, task.grade_id


def test_reference_gets_full_marks_and_the_release_none_with_reasons():
    source = grade_notebook(SOURCE / P2, ["test_fm_sample"])["test_fm_sample"]
    assert source.points == 4 and source.messages == []
    release = grade_notebook(RELEASE / P2, ["test_fm_sample"])["test_fm_sample"]
    assert release.points == 0
    assert release.messages == ["FlowMatchingSchedule.sample (p2_flow_matching.ipynb cell fm_schedule) is not filled "
                                "in yet (it raises NotImplementedError)"]


def _write(tmp_path, name, cell, old, new):
    from autograder.course.bugs import Submission

    return Submission("custom", name, ((cell, old, new),)).write(tmp_path)


def _with_limits(monkeypatch, grade_id, **limits):
    task = TASKS[grade_id]
    monkeypatch.setitem(TASKS, grade_id, dataclasses.replace(task, **limits))
    return TASKS[grade_id]


@pytest.mark.parametrize("sandboxed", [True, False], ids=["sandboxed", "unsandboxed"])
def test_an_endless_loop_runs_out_of_cpu_time_and_scores_zero(sandboxed, tmp_path, monkeypatch):
    from autograder.grading import grade
    from autograder.grading import sandbox

    if not sandboxed:  # the instructor's flag: the worker is a plain process, with the same CPU limit
        monkeypatch.setenv(sandbox.UNSANDBOXED, "1")

    path = _write(tmp_path, P1, "bc_loss", "    return F.mse_loss(policy(states), actions)\n",
                  "    while True:\n        pass\n")
    result = grade.grade_task(_with_limits(monkeypatch, "test_bc_loss", cpu_seconds=10), path)
    assert result.points == 0 and "more than the grader's 10 s of CPU time" in result.messages[0], result.messages


def test_code_that_waits_is_not_cut_at_its_cpu_time_but_at_the_wall_backstop(tmp_path, monkeypatch):
    """CPU time decides, not wall time (which a busy machine stretches): an answer that first waits
    longer than the task's CPU time still gets its points; one that waits for ever meets the backstop."""
    from autograder.grading import grade

    waits_once = ("    import time\n    if not hasattr(time, 'waited'):\n        time.waited = True\n"
                  "        time.sleep(15)\n    return F.mse_loss(policy(states), actions)\n")
    path = _write(tmp_path, P1, "bc_loss", "    return F.mse_loss(policy(states), actions)\n", waits_once)
    result = grade.grade_task(_with_limits(monkeypatch, "test_bc_loss", cpu_seconds=14), path)
    assert (result.points, result.messages) == (TASKS["test_bc_loss"].points, []), result.messages

    path = _write(tmp_path, P1, "bc_loss", "    return F.mse_loss(policy(states), actions)\n",
                  "    import time\n    time.sleep(10**6)\n")
    result = grade.grade_task(_with_limits(monkeypatch, "test_bc_loss", cpu_seconds=12, wall_backstop=15), path)
    assert result.points == 0 and "did not finish within the grader's 15 s" in result.messages[0], result.messages


def test_task_limits_are_whole_seconds_and_the_wall_backstop_leaves_room_for_a_busy_machine():
    from autograder.course.tasks import WALL_PER_CPU, Task

    for task in TASKS.values():
        assert task.wall_seconds >= WALL_PER_CPU * task.cpu_seconds >= 2 * task.cpu_seconds
        assert task.harness_seconds > task.wall_seconds
    for bad in (0, -5, 1.5, True):
        with pytest.raises(ValueError, match="cpu_seconds"):
            Task("test_x", "x.ipynb", 1, cpu_seconds=bad)


def test_code_that_kills_its_process_scores_zero_with_a_reason(tmp_path):
    path = _write(tmp_path, P1, "bc_loss", "    return F.mse_loss(policy(states), actions)\n",
                  "    import os\n    os._exit(3)\n")
    result = grade_notebook(path, ["test_bc_loss"])["test_bc_loss"]
    assert result.points == 0 and "ended early" in result.messages[0]


def test_messages_speak_of_the_students_code_not_the_checks(tmp_path):
    path = ALL["tau_plus_dt"].write(tmp_path)
    result = grade_notebook(path, ["test_fm_sample"])["test_fm_sample"]
    assert result.messages == ["with num_steps = 1, query 0 was at tau = 1; it should be at tau = 0 "
                               "(the first query is at tau = 0)"]
    text = " ".join(result.messages)
    assert "def check_" not in text and "assert " not in text and "probe" not in text.lower()


def test_a_foreign_notebook_is_refused(tmp_path):
    other = tmp_path / "homework.ipynb"
    other.write_text("{}")
    out = subprocess.run([sys.executable, "-m", "autograder", str(other)], capture_output=True, text=True)
    assert out.returncode == 1 and "not a graded notebook of this course" in out.stderr


def test_json_report_and_repeatable_grades(tmp_path):
    command = [sys.executable, "-m", "autograder", str(SOURCE / P1), "--task", "test_bc_policy", "--json"]
    # The grader is not installed: it runs from the kit, which tool_env puts on PYTHONPATH.
    first = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, env=tool_env())
    second = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, env=tool_env())
    report = json.loads(first.stdout.strip().splitlines()[-1])
    assert report == json.loads(second.stdout.strip().splitlines()[-1])
    entry = report["notebooks"][str(SOURCE / P1)]
    assert entry["tasks"]["test_bc_policy"] == {"points": 3.0, "max_points": 3, "messages": [], "figures": []}
    assert entry["total"] == 3.0 and entry["max_total"] == 3


FAST_SAMPLES = {"swapped_noise_and_data", "one_tau_per_batch", "no_sigmoid", "torch_lerp"}
# P3's entries start three worker processes each for their quick tasks: make test grades
# a labelling bug and a beta bug; make test-catalogue all of them.
P3_QUICK_IN_MAKE_TEST = {"labels_from_the_learner", "beta_never_decays"}
# Entries whose graded training is a policy of their own (the others behave as the reference
# and share its training): 35 to 50 s each on 2 cores at a 43 ms training step. `make test`
# runs two of P2's (velocity_sign fails the hard course, sum_not_mean passes it) and two of
# P3's (labels_from_the_learner fails both settings, labels_from_the_expert_path flies the hard
# course and tips over with the tilt; the reference's flights are graded by the answer-key
# tests); `make test-catalogue` runs the others.
OWN_TRAINING_CATALOGUE_ONLY = {"rand_noise", "swapped_noise_and_data", "shared_noise", "noise_not_resampled",
                               "rand_vs_randn_tau", "one_tau_per_batch", "loss_against_x1", "fixed_tau",
                               "missing_clamp", "random_expert_labels", "upper_expert_of_its_own",
                               "only_the_last_iteration", "new_data_first", "beta_one_iteration_late", "labels_row_by_row",
                               "aggregate_with_vstack", "beta_never_decays", "labels_without_the_states", "plain_bc"}


def _graded_whole(submission) -> bool:
    """Its quick tasks are graded with its slow ones in make test's end-to-end test: one hand-in, one zygote,
    as a class round grades it, instead of a second grading of the same notebook."""
    return submission.name not in OWN_TRAINING_CATALOGUE_ONLY and (
        submission.notebook != "p3_dagger.ipynb" or submission.name in P3_QUICK_IN_MAKE_TEST)


def _quick_marks(submission):
    if submission.name in FAST_SAMPLES:
        return ()
    if submission.notebook == "p3_dagger.ipynb" and submission.name not in P3_QUICK_IN_MAKE_TEST:
        return (pytest.mark.slow, pytest.mark.catalogue)
    return pytest.mark.slow


# The quick tasks alone: of the entries not graded whole below, and a few samples for make test-fast.
@pytest.mark.parametrize(
    "submission",
    [pytest.param(s, marks=_quick_marks(s)) for s in BUGS + CORRECT_VARIANTS
     if s.name in FAST_SAMPLES or not _graded_whole(s)],
    ids=lambda s: s.name,
)
def test_catalogue_on_the_quick_tasks(submission, tmp_path):
    path = submission.write(tmp_path)
    quick = [t for t in QUICK if TASKS[t].notebook == submission.notebook]
    results = grade_notebook(path, quick)
    expected = submission.expected()
    assert {g: r.points for g, r in results.items()} == {g: expected[g] for g in quick}, submission.note


@pytest.mark.slow
@pytest.mark.parametrize(
    "submission",
    [pytest.param(s, marks=pytest.mark.catalogue if s.name in OWN_TRAINING_CATALOGUE_ONLY else ())
     for s in BUGS + CORRECT_VARIANTS],
    ids=lambda s: s.name,
)
def test_catalogue_end_to_end(submission, tmp_path):
    """The slow tasks of the entry's notebook, and its quick ones where it is graded whole."""
    path = submission.write(tmp_path)
    graded = [t.grade_id for t in tasks_of(submission.notebook) if _graded_whole(submission) or t.grade_id not in QUICK]
    results = grade_notebook(path, graded)
    expected = submission.expected()
    assert {g: r.points for g, r in results.items()} == {g: expected[g] for g in graded}, (
        submission.note, {g: r.messages for g, r in results.items()})


@pytest.mark.parametrize("name, task, cause", [
    ("while_tau_below_one", "test_fm_sample", "a `while tau < 1` loop that adds dt can overshoot"),
    ("clamp_every_step", "test_fm_sample", "sample clamps inside the loop"),
    ("missing_clamp", "test_fm_sample", "without clamping it"),
    ("unbroadcast_tau", "test_fm_interpolate", "give it a trailing axis (t.reshape(-1, 1))"),
])
def test_messages_name_the_blank_and_the_real_cause(name, task, cause, tmp_path):
    results = grade_notebook(ALL[name].write(tmp_path), [task])
    assert any(cause in message for message in results[task].messages), results[task].messages
    assert not any("constant velocity of 0.3" in m for m in results[task].messages), "blamed the wrong step"


class _FinishedChecks:
    """Stands in for the background ``python -m autograder`` process (its output already in its files)."""

    returncode = 0

    def wait(self, timeout=None):
        return self.returncode


def _graded_notebook():
    import nbformat

    cell = nbformat.v4.new_code_cell('check("test_bc_policy")', metadata={"nbgrader": {
        "grade": True, "solution": False, "grade_id": "test_bc_policy", "points": 3}})
    # What a kernel that blanked the cell leaves: no error, so stock nbgrader would give full marks.
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text="")]
    return nbformat.v4.new_notebook(cells=[cell])


@pytest.mark.parametrize("out, points, text", [
    (GradingReport({"x.ipynb": NotebookReport({"test_bc_policy": {
        "points": 2.0, "max_points": 3, "messages": ["BCPolicy has 2 nn.Linear layers"]}}, 2.0, 3.0, "x.ipynb")},
        sandboxed=True).line(), 2.0,
     "- BCPolicy has 2 nn.Linear layers\ntest_bc_policy: 2 / 3 points\n"),
    ("not a report", 0.0, "- the grader could not run its checks on this notebook\ntest_bc_policy: 0 / 3 points\n"),
])
def test_graded_cells_get_the_points_of_the_grader_not_of_the_kernel(out, points, text, tmp_path):
    from nbgrader.utils import determine_grade

    from autograder.classroom.nbgrader_points import _KEY, ScoreFromHiddenChecks

    nb = _graded_notebook()
    folder = tmp_path / "checks"
    folder.mkdir()
    (folder / "out.txt").write_text(out)
    (folder / "err.txt").write_text("a traceback")
    resources = {_KEY: {"process": _FinishedChecks(), "folder": str(folder), "notebook": "x.ipynb"}}
    nb, resources = ScoreFromHiddenChecks().preprocess(nb, resources)
    (cell,) = nb.cells
    assert cell.outputs[0]["text"] == text
    assert determine_grade(cell) == (points, 3.0)
    assert _KEY not in resources and not folder.exists()


def test_a_students_later_notebook_is_checked_early_and_that_run_is_kept_only_for_the_same_answers(
        tmp_path, monkeypatch):
    import nbformat
    from traitlets.config import Config

    from autograder.classroom import nbgrader_points
    from autograder.classroom.nbgrader_points import _EARLY, _KEY, StartHiddenChecks
    from autograder.course.paths import P1_NOTEBOOK, P2_NOTEBOOK, source_notebook

    started, discarded = [], []

    def fake_start(nb, name):
        run = {"answers": nbgrader_points.answer_cells(nb), "name": name, "n": len(started)}  # n: which start
        started.append(run)
        return run

    monkeypatch.setattr(nbgrader_points, "_start", fake_start)
    monkeypatch.setattr(nbgrader_points, "_discard", discarded.append)
    monkeypatch.setattr(nbgrader_points, "prepare_demos", lambda *a, **k: None)
    for student in ("ada", "bo"):
        folder = tmp_path / "submitted" / student / "hw1"
        folder.mkdir(parents=True)
        for name in (P1_NOTEBOOK, P2_NOTEBOOK):
            (folder / name).write_bytes(source_notebook(name).read_bytes())
    config = Config()
    config.CourseDirectory.root = str(tmp_path)

    def grade(student, name, nb=None):
        nb = nb or nbformat.read(str(source_notebook(name)), as_version=4)
        resources = {"nbgrader": {"notebook": name.removesuffix(".ipynb"), "student": student, "assignment": "hw1"}}
        return StartHiddenChecks(config=config).preprocess(nb, resources)[1][_KEY]

    try:
        # ada: Problem 2's checks start with Problem 1's, and are the ones kept for it.
        assert grade("ada", P1_NOTEBOOK) == started[0] and started[0]["name"] == P1_NOTEBOOK
        assert [r["name"] for r in started] == [P1_NOTEBOOK, P2_NOTEBOOK] and _EARLY == {("ada", P2_NOTEBOOK): started[1]}
        assert grade("ada", P2_NOTEBOOK) == started[1]
        assert len(started) == 2 and not discarded and not _EARLY
        # bo: nbgrader's copy of Problem 2 has other answer cells than the file: its checks start again.
        grade("bo", P1_NOTEBOOK)
        bo_early = started[3]
        changed = nbformat.read(str(source_notebook(P2_NOTEBOOK)), as_version=4)
        answer = next(c for c in changed.cells if c.metadata.get("nbgrader", {}).get("grade_id") == "fm_loss")
        answer.source += "\n# edited"
        assert grade("bo", P2_NOTEBOOK, changed) == {"answers": nbgrader_points.answer_cells(changed),
                                                       "name": P2_NOTEBOOK, "n": 4}
        assert discarded == [bo_early]
        # A student whose later notebook nbgrader never reached: the early run goes when the next student starts.
        grade("ada", P1_NOTEBOOK)
        ada_early = started[6]
        grade("bo", P1_NOTEBOOK)
        assert discarded == [bo_early, ada_early] and _EARLY == {("bo", P2_NOTEBOOK): started[8]}
    finally:
        _EARLY.clear()


def test_the_studies_are_not_run_again_and_show_their_outputs_as_handed_in(tmp_path):
    import nbformat
    from traitlets.config import Config

    from autograder.classroom.nbgrader_execute import NOT_RERUN, NOT_RERUN_NO_OUTPUTS, OUTPUTS_TOO_LARGE, RestartingExecute

    def cell(grade_id, source, outputs=()):
        return nbformat.v4.new_code_cell(source, outputs=list(outputs), metadata={"nbgrader": {
            "grade": False, "solution": False, "locked": True, "grade_id": grade_id}})

    def notebook(with_outputs):
        mine = [nbformat.v4.new_output("stream", name="stdout", text="from my own run\n")] if with_outputs else []
        return nbformat.v4.new_notebook(cells=[
            cell("setup", "x = 1"), cell("study", "print('ran again'); x = 5", mine), cell("after", "print(x + 1)")])

    handed_in = tmp_path / "submitted" / "ada" / "hw1"
    handed_in.mkdir(parents=True)
    nbformat.write(notebook(with_outputs=True), str(handed_in / "p1_behaviour_cloning.ipynb"))
    config = Config()
    config.CourseDirectory.root = str(tmp_path)
    config.RestartingExecute.not_rerun = {"p1_behaviour_cloning": ["study"]}
    resources = {"nbgrader": {"notebook": "p1_behaviour_cloning", "student": "ada", "assignment": "hw1"},
                 "metadata": {"path": str(tmp_path)}}
    nb, _ = RestartingExecute(config=config).preprocess(notebook(with_outputs=False), resources)
    texts = [[o.get("text") for o in c.outputs] for c in nb.cells]
    assert texts == [[], [NOT_RERUN, "from my own run\n"], ["2\n"]]  # the study did not run: x stayed 1
    assert nb.cells[1].execution_count is None
    config.RestartingExecute.handed_in_output_mb = 0
    nb, _ = RestartingExecute(config=config).preprocess(notebook(with_outputs=False), resources)
    assert [o["text"] for o in nb.cells[1].outputs] == [NOT_RERUN, OUTPUTS_TOO_LARGE.format(limit=0)]
    handed_in_without_outputs = tmp_path / "submitted" / "bo" / "hw1"
    handed_in_without_outputs.mkdir(parents=True)
    nbformat.write(notebook(with_outputs=False), str(handed_in_without_outputs / "p1_behaviour_cloning.ipynb"))
    resources["nbgrader"]["student"] = "bo"
    nb, _ = RestartingExecute(config=config).preprocess(notebook(with_outputs=False), resources)
    assert [o["text"] for o in nb.cells[1].outputs] == [NOT_RERUN_NO_OUTPUTS]
    # Another notebook of the course, or a study list of {}: every cell runs.
    config.RestartingExecute.not_rerun = {}
    nb, _ = RestartingExecute(config=config).preprocess(notebook(with_outputs=False), resources)
    assert [[o.get("text") for o in c.outputs] for c in nb.cells] == [[], ["ran again\n"], ["6\n"]]


def test_the_studies_are_ungraded_cells_whose_names_no_later_cell_reads():
    import ast
    import json

    from autograder.classroom.nbgrader_execute import STUDIES
    from autograder.course.paths import NOTEBOOKS, source_notebook
    from flappy.notebook_loader import without_ipython_syntax

    assert set(STUDIES) == {name.removesuffix(".ipynb") for name in NOTEBOOKS}
    for name, studies in STUDIES.items():
        cells = [c for c in json.loads(source_notebook(f"{name}.ipynb").read_text())["cells"]
                 if c["cell_type"] == "code"]
        ids = [c["metadata"]["nbgrader"].get("grade_id") for c in cells]
        assert set(studies) <= set(ids), f"{name}: no cell {set(studies) - set(ids)}"
        defined = set()
        for cell, grade_id in zip(cells, ids):
            meta = cell["metadata"]["nbgrader"]
            tree = ast.parse(without_ipython_syntax("".join(cell["source"])))
            if grade_id in studies:
                assert meta["locked"] and not meta["grade"] and not meta["solution"], f"{name} {grade_id}"
                defined |= {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
            else:
                read = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
                assert not read & defined, f"{name} {grade_id} reads {read & defined}, defined by a study not re-run"
