"""The harness server: each task's harness forked from a process that imported torch once, as a fresh process."""

import os
import signal
from pathlib import Path

import pytest

from autograder.course.paths import tool_env
from autograder.grading import harness_forkserver

CHECKS = """
import os, sys, time

def test_sees_its_own_folder_and_environment():
    assert os.getcwd() == os.environ["EXPECTED_CWD"]
    assert "torch" in sys.modules  # forked from the server, which imported it
    print("OUTPUT-OF-THE-HARNESS")

def test_waits_when_asked():
    if os.environ.get("WAIT"):
        time.sleep(600)

def test_loads_no_plugin_it_was_not_given():
    if "ONLY_NAMED_PLUGINS" in os.environ:
        assert not any(name.startswith(("xdist", "pytest_timeout", "anyio.pytest_plugin")) for name in sys.modules)

def test_the_meta_device_is_warmed_when_asked():
    # The meta device's first operation imports sympy, among 800 modules.
    if "META_WARMED" in os.environ:
        assert ("sympy" in sys.modules) == (os.environ["META_WARMED"] == "1")
"""


@pytest.fixture
def checks(tmp_path):
    folder = tmp_path / "checks"
    folder.mkdir()
    (folder / "test_probe.py").write_text(CHECKS)
    work = tmp_path / "work"
    work.mkdir()
    yield folder / "test_probe.py", work
    harness_forkserver.close()


def _args(path: Path) -> list[str]:
    return [str(path), "-q", "-s", "-p", "no:cacheprovider", "--rootdir", str(path.parent)]


def test_a_forked_harness_runs_in_its_folder_with_its_environment_after_its_limits(checks):
    path, work = checks
    limited = []

    def limit(pid):
        # Limited before it runs a line: it has written nothing yet, and it is not this process.
        assert pid != os.getpid() and not (work / ".harness-output").exists()
        limited.append(pid)

    first = harness_forkserver.run_harness(_args(path), tool_env(EXPECTED_CWD=str(work)), str(work), limit, 120)
    assert first.status == 0, first.output
    assert "OUTPUT-OF-THE-HARNESS" in first.output and f"{CHECKS.count('def test_')} passed" in first.output
    again = harness_forkserver.run_harness(_args(path), tool_env(EXPECTED_CWD=str(work)), str(work), limit, 120)
    assert again.status == 0 and len(set(limited)) == 2  # a process of its own each time
    assert not (work / ".harness-output").exists()


def test_a_failing_harness_reports_its_status_and_one_past_its_wall_limit_is_killed(checks):
    path, work = checks
    failed = harness_forkserver.run_harness(_args(path), tool_env(EXPECTED_CWD="elsewhere"), str(work), lambda pid: None, 120)
    assert failed.status == 1 and "AssertionError" in failed.output
    stuck = harness_forkserver.run_harness(_args(path), tool_env(EXPECTED_CWD=str(work), WAIT="1"), str(work),
                                       lambda pid: None, 5)
    assert stuck.status is None
    after = harness_forkserver.run_harness(_args(path), tool_env(EXPECTED_CWD=str(work)), str(work), lambda pid: None, 120)
    assert after.status == 0, after.output  # the server goes on serving


def test_the_graders_harness_loads_only_the_plugins_it_names(checks):
    from autograder.grading.grade import _grader_env

    path, work = checks
    env = {**_grader_env(), "EXPECTED_CWD": str(work), "ONLY_NAMED_PLUGINS": "1"}
    done = harness_forkserver.run_harness(_args(path), env, str(work), lambda pid: None, 120)
    assert done.status == 0, done.output
    without = harness_forkserver.run_harness(_args(path), {**env, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": ""}, str(work),
                                         lambda pid: None, 120)
    assert without.status == 1 and "AssertionError" in without.output  # the check sees when plugins load


def test_a_signal_is_reported_as_subprocess_reports_it(checks):
    path, work = checks
    done = harness_forkserver.run_harness(_args(path), tool_env(EXPECTED_CWD=str(work)), str(work),
                                      lambda pid: os.kill(pid, signal.SIGXCPU), 120)
    assert done.status == -signal.SIGXCPU


def test_a_dead_server_is_replaced_and_a_task_it_dropped_runs_as_a_plain_process(checks, monkeypatch):
    path, work = checks
    env = tool_env(EXPECTED_CWD=str(work))
    assert harness_forkserver.run_harness(_args(path), env, str(work), lambda pid: None, 120).status == 0
    harness_forkserver._server.process.kill()
    harness_forkserver._server.process.wait()
    assert harness_forkserver.run_harness(_args(path), env, str(work), lambda pid: None, 120).status == 0
    # A server that dies while the harness runs: the task is started again as `python -m pytest`.
    plain = []
    original = harness_forkserver._plain_harness
    monkeypatch.setattr(harness_forkserver, "_plain_harness", lambda *a: plain.append(a) or original(*a))

    def kill_the_server_once(pid):
        if harness_forkserver._server is not None:
            harness_forkserver._server.process.kill()

    rerun = harness_forkserver.run_harness(_args(path), env, str(work), kill_the_server_once, 120)
    assert len(plain) == 1
    # The plain process is no fork of the server: it ran the checks with torch not imported beforehand.
    assert rerun.status == 1 and "in sys.modules" in rerun.output, rerun.output


def test_a_warm_up_runs_once_in_the_server_and_every_later_harness_inherits_it(checks):
    path, work = checks
    harness_forkserver.close()  # a server of its own, warmed by nothing yet

    def run(warmed: str, warm=()):
        env = tool_env(EXPECTED_CWD=str(work), META_WARMED=warmed)
        return harness_forkserver.run_harness(_args(path), env, str(work), lambda pid: None, 120, warm=warm)

    first = run("0")
    assert first.status == 0, first.output
    asked = run("1", warm=("meta",))
    assert asked.status == 0, asked.output
    later = run("1")
    assert later.status == 0, later.output


def test_the_tasks_whose_checks_use_the_meta_device_are_the_ones_warmed_for_it():
    import re

    from autograder.course.tasks import TASKS
    from autograder.grading.grade import META_DEVICE_TASKS

    root = Path(__file__).resolve().parents[1]
    using = set()
    for task in TASKS.values():
        text = task.checks.read_text()
        for module in re.findall(r"from (flappy\.public_checks\.\w+) import", text):
            text += (root / (module.replace(".", "/") + ".py")).read_text()
        if 'device="meta"' in text:
            using.add(task.grade_id)
    assert using == META_DEVICE_TASKS
