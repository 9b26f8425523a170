import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


def shared_tmp(tmp_path_factory):
    """A folder of this test run that every pytest-xdist worker sees (the worker's own one without xdist)."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    base = tmp_path_factory.getbasetemp()
    if not run:
        return base
    folder = base.parent / f"shared-{run}"
    folder.mkdir(exist_ok=True)
    return folder


# The longest end-to-end tests (as measured on a 2-core machine), in two queues, longest first. With
# `--dist worksteal` (make test) pytest-xdist gives its first worker the first half of the list and its second
# worker the other half, and an idle worker takes tests from the end of the other's queue: so each half starts
# with its own long tests and ends with short ones. The first queue starts with the one catalogue entry that
# trains the reference's flow-matching policy (every later grading of the reference reads that training
# back), so that the tests of the second queue that need it come to it late enough not to wait.
FIRST_QUEUE = [
    "test_catalogue_end_to_end[off_by_one_loop]",
    "test_a_class_round_trip_in_parallel_into_postgres",
    "test_p1_with_the_answers_runs_all_with_every_check_passing",
    "test_every_broken_hand_in_gets_its_points_through_nbgrader_and_its_feedback_says_what_was_repaired",
    "test_rerun_all_runs_every_cell_and_grades_the_same",
    "test_a_hanging_cell_and_a_dead_kernel_cost_only_their_own_cells",
    "test_points_come_from_the_grader_whatever_the_kernel_does_to_the_graded_cells",
]
SECOND_QUEUE = [
    "test_the_bundle_installs_in_a_fresh_environment_with_jupyter_set_up_for_students",
    "test_catalogue_end_to_end[sum_not_mean]",
    "test_catalogue_end_to_end[velocity_sign]",
    "test_a_gradebook_server_stopped_mid_run_loses_nothing_and_the_rerun_completes",
    "test_run_autograder_grades_the_answer_key_the_release_and_an_attacking_catalogue_bug",
    "test_the_default_no_rerun_grades_the_answer_key_fully_and_its_feedback_shows_the_grader",
    "test_an_attacking_hand_in_gets_its_points_and_touches_nothing",
    "test_a_killed_worker_is_regraded_once_and_a_hanging_submission_only_times_out",
    "test_a_term_collected_from_canvas_graded_in_parallel_into_postgres_and_exported_with_the_late_penalty",
]


def _queue_name(item) -> str:
    name = getattr(item, "originalname", item.name)
    return item.name if item.name in FIRST_QUEUE + SECOND_QUEUE else name


@pytest.hookimpl(trylast=True)  # after -m and -k have deselected what does not run
def pytest_collection_modifyitems(config, items):
    first = {name: rank for rank, name in enumerate(FIRST_QUEUE)}
    second = {name: rank for rank, name in enumerate(SECOND_QUEUE)}
    heads = sorted((i for i in items if _queue_name(i) in first), key=lambda i: first[_queue_name(i)])
    tails = sorted((i for i in items if _queue_name(i) in second), key=lambda i: second[_queue_name(i)])
    rest = [i for i in items if _queue_name(i) not in first and _queue_name(i) not in second]
    rest.sort(key=lambda i: i.get_closest_marker("slow") is None)  # the slow rest first, the quick tests last
    half = len(items) // 2
    room_front, room_back = half - len(heads), len(items) - half - len(tails)
    front, back = [], []
    for index, item in enumerate(rest):  # in turn, so that both halves get slow and quick tests
        if (index % 2 == 0 and len(front) < room_front) or len(back) >= room_back:
            front.append(item)
        else:
            back.append(item)
    items[:] = heads + front + tails + back


@pytest.fixture(scope="session")
def run_tmp_path(tmp_path_factory):
    return shared_tmp(tmp_path_factory)


@pytest.fixture(scope="session")
def student_env(run_tmp_path):
    """The student bundle installed in a fresh virtual environment: built once a run, whichever worker asks first.

    The bundle's install test and the browser tests share it (tests/student_env.py); the
    other worker waits on a file lock while one builds it.
    """
    from student_env import student_environment

    return student_environment(run_tmp_path / "student-env")


# Tests that watch what a hand-in's code does while the checks run (an attack, a limit, a sandbox, the
# Gradescope zip's own grader): every check of theirs runs afresh, never read back from another test's report.
CHECKS_RUN_AFRESH = {"test_red_team", "test_sandbox", "test_kernel_sandbox", "test_harness_bounds", "test_gradescope"}


@pytest.fixture(autouse=True)
def _private_cache(request, tmp_path_factory, monkeypatch):
    """Demonstrations go to a cache folder of the test run, never the user's; so do the grader's trainings.

    The tests grade the same code many times (the reference in most of them): with
    ``AUTOGRADER_TRAIN_CACHE`` each distinct training and evaluation runs once per run of
    the tests, whichever test needs it first, and with ``AUTOGRADER_REPORT_CACHE`` each
    distinct task's checks on the same answers (autograder/grading/training_cache.py,
    whose keys tests/test_rerun_and_cache.py holds apart); with ``AUTOGRADER_COURSE_CACHE``
    each distinct course folder with its own SQLite gradebook is generated once
    (autograder/course/upkeep.py). Every nbgrader, Dask worker and grader process a test
    starts inherits them.
    """
    shared = shared_tmp(tmp_path_factory)
    monkeypatch.setenv("FLAPPY_CACHE_DIR", str(shared / "flappy-cache"))
    monkeypatch.setenv("AUTOGRADER_TRAIN_CACHE", str(shared / "grader-training"))
    monkeypatch.setenv("AUTOGRADER_COURSE_CACHE", str(shared / "courses"))
    if request.module.__name__.rpartition(".")[2] in CHECKS_RUN_AFRESH:
        monkeypatch.delenv("AUTOGRADER_REPORT_CACHE", raising=False)
    else:
        monkeypatch.setenv("AUTOGRADER_REPORT_CACHE", str(shared / "grader-reports"))


def constant_chunk(column_fn):
    """A numpy policy that aims every step of the chunk at ``column_fn(states)`` (B,)."""

    def policy(states):
        return np.repeat(np.asarray(column_fn(states), dtype=np.float32)[:, None], 20, axis=1)

    return policy


@pytest.fixture
def midpoint_policy():
    return constant_chunk(lambda s: (s[:, 1] + s[:, 2]) / 2)


@pytest.fixture
def upper_gap_policy():
    return constant_chunk(lambda s: s[:, 1])


@pytest.fixture
def lower_gap_policy():
    return constant_chunk(lambda s: s[:, 2])
