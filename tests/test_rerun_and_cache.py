"""What the kernel runs again under autograde (RestartingExecute.rerun), and the grader's shared trainings."""

from __future__ import annotations

import json
import threading
import time

import nbformat
import numpy as np
import pytest
from jupyter_client.manager import KernelManager
from traitlets.config import Config

from autograder.course.bugs import ALL, CORRECT_VARIANTS
from autograder.classroom.nbgrader_execute import NOT_RERUN_NOTEBOOK, NOTE_MARK, RestartingExecute, kernel_rerun
from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, ROOT
from autograder.course.paths import P1_NOTEBOOK as P1
from autograder.course.paths import P2_NOTEBOOK as P2
from autograder.course.tasks import TASKS

ANSWER_KEY = ROOT / "solutions" / "hw1"


def _cell(source, outputs=(), grade_id=None, execution_count=None):
    metadata = {"nbgrader": {"grade": False, "solution": False, "locked": True, "grade_id": grade_id}} if grade_id else {}
    return nbformat.v4.new_code_cell(source, outputs=list(outputs), metadata=metadata,
                                     execution_count=execution_count)


def _printed(text):
    return nbformat.v4.new_output("stream", name="stdout", text=text)


class _NoKernel(KernelManager):
    """A kernel manager that fails the test if anything starts it."""

    def __init__(self, *args, **kwargs):
        raise AssertionError("a kernel was started")


def _course_config(tmp_path, handed_in, **settings):
    folder = tmp_path / "submitted" / "ada" / "hw1"
    folder.mkdir(parents=True, exist_ok=True)
    nbformat.write(handed_in, str(folder / "p1_behaviour_cloning.ipynb"))
    config = Config()
    config.CourseDirectory.root = str(tmp_path)
    for name, value in settings.items():
        setattr(config.RestartingExecute, name, value)
    resources = {"nbgrader": {"notebook": "p1_behaviour_cloning", "student": "ada", "assignment": "hw1"},
                 "metadata": {"path": str(tmp_path)}}
    return config, resources


def test_without_a_rerun_no_kernel_starts_and_every_cell_keeps_its_outputs_as_handed_in(tmp_path):
    handed_in = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_markdown_cell("# P1"),
        _cell("x = 1", [], "setup", 1),
        _cell("print(x)", [_printed("1\n")], execution_count=2),
        _cell("print(x)", [_printed("1 again\n")], execution_count=3),  # the same source twice: in order
        _cell("check('test_bc_policy')  # edited by the student", [_printed("mine\n")], "test_bc_policy", 4),
        _cell("print('inserted')", [_printed("inserted\n")], execution_count=5),
    ])
    # What nbgrader hands the preprocessor: outputs cleared, the graded cell restored from the source.
    prepared = nbformat.reads(nbformat.writes(handed_in), as_version=4)
    for cell in prepared.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    prepared.cells[4].source = "check('test_bc_policy')"
    config, resources = _course_config(tmp_path, handed_in, rerun="none", kernel_manager_class=_NoKernel)

    nb, _ = RestartingExecute(config=config).preprocess(prepared, resources)

    assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source == NOT_RERUN_NOTEBOOK
    assert nb.cells[0].metadata[NOTE_MARK] == "not_rerun"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert [[o.get("text") for o in c.outputs] for c in code] == [[], ["1\n"], ["1 again\n"], [], ["inserted\n"]]
    assert [c.execution_count for c in code] == [1, 2, 3, None, 5]


def test_without_a_rerun_a_hand_in_that_cannot_be_read_keeps_the_grader_cells_alone(tmp_path):
    prepared = nbformat.v4.new_notebook(cells=[_cell("x = 1", [], "setup")])
    config = Config()
    config.CourseDirectory.root = str(tmp_path)
    config.RestartingExecute.rerun = "none"
    config.RestartingExecute.kernel_manager_class = _NoKernel
    resources = {"nbgrader": {"notebook": "p1_behaviour_cloning", "student": "ada", "assignment": "hw1"}}
    nb, _ = RestartingExecute(config=config).preprocess(prepared, resources)
    assert [c.cell_type for c in nb.cells] == ["markdown", "code"] and nb.cells[1].outputs == []


def test_rerun_all_runs_the_studies_too(tmp_path):
    handed_in = nbformat.v4.new_notebook(cells=[
        _cell("x = 1", [], "setup"), _cell("print('ran again'); x = 5", [_printed("mine\n")], "study"),
        _cell("print(x + 1)", [], "after")])
    config, resources = _course_config(tmp_path, handed_in, rerun="all",
                                       not_rerun={"p1_behaviour_cloning": ["study"]})
    prepared = nbformat.reads(nbformat.writes(handed_in), as_version=4)
    prepared.cells[1].outputs = []
    nb, _ = RestartingExecute(config=config).preprocess(prepared, resources)
    assert [[o.get("text") for o in c.outputs] for c in nb.cells] == [[], ["ran again\n"], ["6\n"]]


def test_the_setting_is_read_from_the_config_and_checked_on_the_command_line():
    from autograder.classroom.class_round import autograde_options

    config = Config()
    assert kernel_rerun(config) == "all_but_studies"  # the class alone; nbgrader_config.py says "none"
    config.RestartingExecute.rerun = "none"
    assert kernel_rerun(config) == "none"
    assert autograde_options(20, "all") == ["--Execute.timeout=20", "--RestartingExecute.rerun=all"]
    assert autograde_options() == []
    with pytest.raises(ValueError, match="rerun must be one of none, all_but_studies, all"):
        autograde_options(rerun="some")
    course_config = (ROOT / "nbgrader_config.py").read_text()
    assert 'c.RestartingExecute.rerun = "none"' in course_config


# --- the grader's shared trainings -----------------------------------------------------------------

class _Run:
    def __init__(self, losses):
        self.losses = losses


def _result(seed):
    from flappy.rollout import EvalResult

    return EvalResult("hard", seed, np.array([1000, 250 + seed]), [None, "divider"], np.array([9, 2]),
                      [None, "double"])


def test_an_outcome_is_computed_once_per_answer_text_and_read_back_exactly(tmp_path, monkeypatch):
    from autograder.grading.training_cache import episodes_once

    monkeypatch.setenv("AUTOGRADER_TRAIN_CACHE", str(tmp_path / "cache"))
    reference = tmp_path / "ref.ipynb"
    reference.write_text((ANSWER_KEY / P2).read_text())
    bug = ALL["sum_not_mean"].write(tmp_path / "bug")
    calls = []

    def fly(seed):
        def run():
            calls.append(seed)
            return _result(seed), _Run([1.0, 0.5])
        return run

    first, losses = episodes_once(reference, "fm_hard", "budget", 0, fly(1))
    again, losses_again = episodes_once(reference, "fm_hard", "budget", 0, fly(2))
    assert calls == [1]
    assert again.lengths.tolist() == first.lengths.tolist() and again.crashes == first.crashes
    assert again.crash_pipe_kinds == first.crash_pipe_kinds and losses_again == losses == [1.0, 0.5]
    episodes_once(bug, "fm_hard", "budget", 0, fly(3))  # other answers
    episodes_once(reference, "fm_hard", "other budget", 0, fly(4))
    episodes_once(reference, "fm_hard", "budget", 1, fly(5))  # another seed
    episodes_once(reference, "bc_easy", "budget", 0, fly(6))  # another task
    assert calls == [1, 3, 4, 5, 6]
    monkeypatch.delenv("AUTOGRADER_TRAIN_CACHE")
    episodes_once(reference, "fm_hard", "budget", 0, fly(7))  # real grading: always afresh
    assert calls == [1, 3, 4, 5, 6, 7]


def test_episodes_of_one_training_are_shared_only_where_the_first_answer_is_the_same_bit_for_bit(
        tmp_path, monkeypatch):
    from flappy import evaluate
    from autograder.grading.training_cache import flights_once

    monkeypatch.setenv("AUTOGRADER_TRAIN_CACHE", str(tmp_path / "cache"))
    queries = []

    def actor(height):
        def act(states):
            queries.append(height)
            return np.full((len(states), 20), height, dtype=np.float32)
        return act

    def fly(training, height, evaluation="hard, 3 episodes, seed 0", seed=0):
        queries.clear()
        result = flights_once(actor(height), training, evaluation,
                              lambda a: evaluate(a, "hard", n_episodes=3, seed=seed, progress=False))
        return result, len(queries)

    first, asked = fly("training-a", 0.5)
    assert asked > 1  # flown: a constant height takes several chunks to crash
    again, asked = fly("training-a", 0.5)
    assert asked == 1, "the first answer was the same: read back"
    assert again.lengths.tolist() == first.lengths.tolist() and again.crashes == first.crashes
    assert again.crash_pipe_kinds == first.crash_pipe_kinds and again.pipes_passed.tolist() == first.pipes_passed.tolist()
    # One float32 step apart, another training, other episodes: each flown afresh.
    assert fly("training-a", float(np.nextafter(np.float32(0.5), np.float32(1))))[1] > 1
    assert fly("training-b", 0.5)[1] > 1
    assert fly("training-a", 0.5, "hard, 3 episodes, seed 1", seed=1)[1] > 1
    assert fly(None, 0.5)[1] > 1  # no training key: the training was not shared
    as_lists = lambda states: np.full((len(states), 20), 0.5).tolist()  # noqa: E731
    result = flights_once(as_lists, "training-a", "hard, 3 episodes, seed 0",
                          lambda a: evaluate(a, "hard", n_episodes=3, seed=0, progress=False))
    assert result.lengths.tolist() == first.lengths.tolist()  # not an array: flown, as the episodes take it
    monkeypatch.delenv("AUTOGRADER_TRAIN_CACHE")
    assert fly("training-a", 0.5)[1] > 1  # real grading: always afresh


def test_two_graders_needing_one_outcome_compute_it_once(tmp_path, monkeypatch):
    from autograder.grading.training_cache import episodes_once

    monkeypatch.setenv("AUTOGRADER_TRAIN_CACHE", str(tmp_path / "cache"))
    notebook = tmp_path / "ref.ipynb"
    notebook.write_text((ANSWER_KEY / P1).read_text())
    calls, inside, release = [], threading.Event(), threading.Event()

    def fly():
        calls.append(1)
        inside.set()
        release.wait(30)
        return _result(0), _Run([0.1])

    first = threading.Thread(target=episodes_once, args=(notebook, "bc_easy", "b", 0, fly))
    first.start()
    inside.wait(30)
    second = threading.Thread(target=episodes_once, args=(notebook, "bc_easy", "b", 0, fly))
    second.start()
    time.sleep(0.5)  # lets the second reach the lock; if it did not yet, it reads the file afterwards
    release.set()
    first.join(30)
    second.join(30)
    assert calls == [1]


def test_a_report_is_kept_once_per_answer_text_name_and_task_and_never_after_a_limit(tmp_path, monkeypatch):
    import dataclasses

    from autograder.grading.training_cache import report_once

    monkeypatch.setenv("AUTOGRADER_REPORT_CACHE", str(tmp_path / "reports"))
    reference = tmp_path / P1
    reference.write_text((ANSWER_KEY / P1).read_text())
    renamed = tmp_path / "renamed.ipynb"
    renamed.write_text(reference.read_text())
    calls = []

    def check(points, message=""):
        def run():
            calls.append(points)
            return [{"check": "c", "points": points, "max_points": 2, "message": message}]
        return run

    task = TASKS["test_bc_loss"]
    assert report_once(reference, task, check(2))[0]["points"] == 2
    assert report_once(reference, task, check(1))[0]["points"] == 2  # read back, not run
    report_once(ALL["bc_sum_loss"].write(tmp_path / "bug"), task, check(0))  # other answers
    report_once(renamed, task, check(3))  # the messages name the file
    report_once(reference, TASKS["test_bc_policy"], check(4))  # another task
    report_once(reference, dataclasses.replace(task, cpu_seconds=task.cpu_seconds + 1), check(5))  # other limits
    assert calls == [2, 0, 3, 4, 5]
    # A report that met a limit says how busy the machine was, and no report says nothing: neither is kept.
    limited = ALL["no_sigmoid"].write(tmp_path / "limited")
    for _ in range(2):
        report_once(limited, task, check(6, "your code used more than the grader's 60 s of CPU time for this task"))
        report_once(limited, TASKS["test_bc_policy"], lambda: calls.append(7))
    assert calls == [2, 0, 3, 4, 5, 6, 7, 6, 7]
    monkeypatch.delenv("AUTOGRADER_REPORT_CACHE")
    report_once(reference, task, check(8))  # real grading: always afresh
    assert calls[-1] == 8


# Catalogue entries whose interpolate or loss trains differently from the reference.
OWN_TRAINING = ["rand_noise", "swapped_noise_and_data", "shared_noise", "noise_not_resampled", "rand_vs_randn_tau",
                "one_tau_per_batch", "loss_against_x1", "fixed_tau", "velocity_sign", "sum_not_mean"]


def test_different_trainings_never_share_a_flow_matching_key(tmp_path):
    from autograder.course.thresholds import FM_HARD_TRAIN, TRAIN_SEED
    from autograder.grading.training_cache import flow_behaviour_key
    from flappy.notebook_loader import load_notebook

    def key(path):
        return flow_behaviour_key(load_notebook(path), FM_HARD_TRAIN, TRAIN_SEED)

    reference = key(ANSWER_KEY / P2)
    keys = {name: key(ALL[name].write(tmp_path / name)) for name in OWN_TRAINING}
    assert reference not in keys.values()
    assert len(set(keys.values())) == len(keys), keys
    # The same training, however written, shares one key: a variant that only restyles the code.
    alike = [s for s in CORRECT_VARIANTS if s.notebook == P2 and key(s.write(tmp_path / s.name)) == reference]
    assert alike, "no correct variant of another style shares the reference's training"
    assert key(ANSWER_KEY / P2) == reference  # and the key is repeatable
    assert flow_behaviour_key(load_notebook(ANSWER_KEY / P2), FM_HARD_TRAIN, TRAIN_SEED + 1) != reference


def test_the_measured_line_says_where_the_episodes_ended():
    from autograder.grading.measurements import describe_episodes
    from flappy.rollout import EvalResult

    result = EvalResult("hard", 7, np.array([1000, 300, 410, 90]), [None, "divider", "pipe", "floor"],
                        None, [None, "double", "single", None])
    line = describe_episodes(result, "your policy")
    assert line == ("measured by the grader: your policy flew 4 episodes of the hard course (seed 7), 450.0 ± 337.7 "
                    "steps (min 90, median 355, max 1000); 1 reached the 1000-step limit; 3 crashed: 1 at a single "
                    "pipe, 1 on a double pipe's divider, 1 with no pipe ahead")
    flawless = EvalResult("easy", 0, np.array([1000, 1000]), [None, None], None, [None, None])
    assert describe_episodes(flawless, "BC").endswith("2 reached the 1000-step limit, none crashed")


# --- through real nbgrader, one test per setting ------------------------------------------------------

def _outputs_text(cell) -> str:
    return "".join("".join(o.get("text", "")) + "".join(o.get("data", {}).get("text/plain", ""))
                   for o in cell.get("outputs", []))


def _graded_cell(notebook: dict, grade_id: str) -> dict:
    return next(c for c in notebook["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == grade_id)


def _hand_in_answer_key(monkeypatch):
    """ada hands in the answer key (the reference with the outputs of its run), cy the release."""
    import autograder.classroom.class_round as classroom

    original = classroom.demo_notebook
    monkeypatch.setattr(classroom, "demo_notebook", lambda kind, name, scratch:
                        ANSWER_KEY / name if kind == "answer key" else original(kind, name, scratch))


def _feedback_text(course, student, notebook) -> str:
    import re
    from html import unescape

    html = (course / "feedback" / student / ASSIGNMENT / notebook.replace(".ipynb", ".html")).read_text()
    return unescape(re.sub(r"<[^>]+>", "", html))


def _grade_a_written_answer_by_hand(course, student, notebook) -> tuple[str, float]:
    """Give ``student`` full marks on the first written answer of ``notebook``, as a TA in formgrader."""
    from nbgrader.api import Gradebook

    with Gradebook(f"sqlite:///{course / 'gradebook.db'}") as gradebook:
        submission = gradebook.find_submission_notebook(notebook.removesuffix(".ipynb"), ASSIGNMENT, student)
        grade = next(g for g in submission.grades if g.auto_score is None)
        grade.manual_score = grade.max_score
        gradebook.db.commit()
        return grade.name, float(grade.max_score)


@pytest.mark.slow
def test_the_default_no_rerun_grades_the_answer_key_fully_and_its_feedback_shows_the_grader(tmp_path, monkeypatch):
    """The course's default: no kernel runs; the answer key gets full marks, the release zero, and the feedback
    is the hand-in's own run with the grader's points, messages and episode figures in the graded cells."""
    from autograder.classroom.class_round import export_grades, nbgrader, run_class

    _hand_in_answer_key(monkeypatch)
    course = tmp_path / "course"
    reports = {r.name: r for r in run_class(course, {"ada": {name: "answer key" for name in NOTEBOOKS},
                                                     "cy": {name: "release" for name in NOTEBOOKS}})}
    assert reports["ada"].scores == {g: float(t.points) for g, t in TASKS.items()}, reports["ada"]
    assert reports["cy"].scores == {g: 0.0 for g in TASKS}, reports["cy"]
    assert not reports["ada"].attention and not reports["cy"].attention
    for name in NOTEBOOKS:
        graded = json.loads((course / "autograded" / "ada" / ASSIGNMENT / name).read_text())
        key = json.loads((ANSWER_KEY / name).read_text())
        assert "".join(graded["cells"][0]["source"]) == NOT_RERUN_NOTEBOOK
        # Every ungraded code cell shows the outputs of the student's own run.
        for mine, theirs in zip([c for c in graded["cells"][1:] if c["cell_type"] == "code"],
                                [c for c in key["cells"] if c["cell_type"] == "code"]):
            if not mine["metadata"].get("nbgrader", {}).get("grade"):
                assert _outputs_text(mine) == _outputs_text(theirs), mine["source"][:80]
        for task in (t for t in TASKS.values() if t.notebook == name):
            said = _outputs_text(_graded_cell(graded, task.grade_id))
            assert f"{task.grade_id}: {task.points:g} / {task.points:g} points" in said
    p1 = json.loads((course / "autograded" / "ada" / ASSIGNMENT / P1).read_text())
    p2 = json.loads((course / "autograded" / "ada" / ASSIGNMENT / P2).read_text())
    assert "50 episodes of the easy course" in _outputs_text(_graded_cell(p1, "test_bc_easy"))
    fm = _outputs_text(_graded_cell(p2, "test_fm_hard"))
    assert "measured by the grader: flow matching trained with your interpolate" in fm
    assert "50 episodes of the hard course" in fm and "reached the 1000-step limit" in fm
    release = json.loads((course / "autograded" / "cy" / ASSIGNMENT / P2).read_text())
    assert "not filled in yet" in _outputs_text(_graded_cell(release, "test_fm_sample"))
    feedback = _feedback_text(course, "ada", P2)
    assert "The grader did not run this notebook again" in feedback and "measured by the grader" in feedback
    # Each task graded on flights shows the grader's figure of them; a hand-in that never flew, a card saying so.
    for student in ("ada", "cy"):
        for task in (t for t in TASKS.values() if t.flights):
            graded = json.loads((course / "autograded" / student / ASSIGNMENT / task.notebook).read_text())
            images = [o for o in _graded_cell(graded, task.grade_id)["outputs"] if "image/png" in o.get("data", {})]
            assert len(images) == 1, (student, task.grade_id)
    page = course / "feedback" / "ada" / ASSIGNMENT / P2.replace(".ipynb", ".html")
    assert "data:image/png;base64," in page.read_text() and page.stat().st_size < 5_000_000
    assert "def check_" not in feedback and "autograder.probes" not in feedback
    # A TA grades a written answer by hand; feedback and export carry it.
    name, points = _grade_a_written_answer_by_hand(course, "ada", P1)
    assert nbgrader(course, "generate_feedback", ASSIGNMENT, "--force").returncode == 0
    done = nbgrader(course, "export", "--to", str(course / "grades.csv"))
    assert done.returncode == 0, done.stderr
    import csv

    rows = {row["student_id"]: row for row in csv.DictReader((course / "grades.csv").open())}
    assert float(rows["ada"]["score"]) == sum(t.points for t in TASKS.values()) + points, (name, rows["ada"])
    assert float(rows["cy"]["score"]) == 0
    assert export_grades(course)["ada"] == reports["ada"].scores


@pytest.mark.slow
def test_rerun_all_runs_every_cell_and_grades_the_same(tmp_path, monkeypatch):
    """Everything re-run: P1's answer key (its studies too, no note of outputs as handed in) full marks, the
    release zero."""
    from autograder.classroom.class_round import run_class
    from autograder.classroom.nbgrader_execute import NOT_RERUN, STUDIES

    _hand_in_answer_key(monkeypatch)
    course = tmp_path / "course"
    reports = {r.name: r for r in run_class(course, {"ada": {P1: "answer key"}, "cy": {P1: "release"}},
                                            rerun="all")}
    p1 = {g: float(t.points) for g, t in TASKS.items() if t.notebook == P1}
    assert {g: reports["ada"].scores[g] for g in p1} == p1, reports["ada"]
    assert {g: reports["cy"].scores[g] for g in p1} == {g: 0.0 for g in p1}
    graded = json.loads((course / "autograded" / "ada" / ASSIGNMENT / P1).read_text())
    assert not any(c["metadata"].get(NOTE_MARK) for c in graded["cells"])
    for study in STUDIES["p1_behaviour_cloning"]:
        cell = _graded_cell(graded, study)
        assert cell["execution_count"] and NOT_RERUN not in _outputs_text(cell), study
    assert "measured by the grader" in _outputs_text(_graded_cell(graded, "test_bc_easy"))
    assert "The grader did not run this notebook again" not in _feedback_text(course, "ada", P1)
