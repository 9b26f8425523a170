"""A notebook's workers forked by one zygote are each what a freshly started worker is.

Each test loads a P2 hand-in whose answer cell also defines ``probe(action)``, which runs
in the worker (the student's side) and reports what it finds there as data.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from autograder.course.bugs import ALL
from autograder.grading import sandbox
from autograder.grading.harness import ForkedWorker, SandboxedWorker, WorkerZygote
from autograder.grading.protocol import ProtocolError

PROBE = r'''
import os as _os, resource as _resource, signal as _signal, subprocess as _subprocess, time as _time
import torch as _torch
import flappy as _flappy

_FIRST_DRAW = float(_torch.rand(1))


def _processes():
    names = []
    for pid in sorted(int(p) for p in _os.listdir("/proc") if p.isdigit()):
        try:
            names.append(open(f"/proc/{pid}/comm").read().strip())
        except OSError:
            pass
    return names


def probe(action):
    if action == "leave":  # what a task could leave behind for the next one
        open("left-behind.txt", "w").write("from the last task")
        _subprocess.Popen(["sleep", "1000"])
        _flappy.LEFT_BEHIND = True
        return None
    if action == "kill the zygote":
        _os.kill(_os.getppid(), _signal.SIGKILL)
        return None
    if action == "spin":
        while True:
            pass
    if action == "sleep":
        _time.sleep(1000)
    try:
        _os.listdir(f"/proc/{_os.getppid()}/fd")
        zygote_fds = "listed"
    except OSError as error:
        zygote_fds = type(error).__name__
    return {"pid": _os.getpid(), "files": sorted(_os.listdir(".")), "left": hasattr(_flappy, "LEFT_BEHIND"),
            "sleeping": _processes().count("sleep"), "first_draw": _FIRST_DRAW, "zygote_fds": zygote_fds,
            "cpu_limit": _resource.getrlimit(_resource.RLIMIT_CPU)[0]}
'''


@pytest.fixture(scope="module")
def hand_in(tmp_path_factory) -> Path:
    path = ALL["torch_lerp"].write(tmp_path_factory.mktemp("hand-in"))
    notebook = json.loads(path.read_text())
    cell = next(c for c in notebook["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == "fm_schedule")
    cell["source"] = PROBE + "\n" + "".join(cell["source"])
    path.write_text(json.dumps(notebook, indent=1))
    return path


pytestmark = pytest.mark.skipif(sandbox.unsandboxed(), reason="the zygote lives in the sandbox")


def _worker(zygote: WorkerZygote | None, hand_in: Path, cpu_seconds: int = 60, wall_seconds: float = 120):
    torch.manual_seed(0)  # the harness's random state travels with each request: the same one for each load
    return SandboxedWorker(cpu_seconds, wall_seconds, zygote=zygote and zygote.path).load(hand_in)


def test_each_task_gets_a_fresh_worker_forked_with_nothing_of_the_last_one(hand_in):
    with WorkerZygote(60, 600) as zygote:
        first = _worker(zygote, hand_in)
        assert isinstance(first.process, ForkedWorker)
        seen_first = first.defs.probe("look")
        first.defs.probe("leave")
        first.close()
        second = _worker(zygote, hand_in, cpu_seconds=17)
        seen = second.defs.probe("look")
        second.close()
    assert isinstance(second.process, ForkedWorker) and seen["pid"] != seen_first["pid"]
    assert seen["files"] == [] and not seen["left"] and seen["sleeping"] == 0, seen
    assert seen["cpu_limit"] == 17 and seen_first["cpu_limit"] == 60
    assert seen["zygote_fds"] == "PermissionError", seen  # the zygote is not dumpable
    with _worker(None, hand_in) as fresh:  # and a worker started afresh draws the same first number
        assert fresh.defs.probe("look")["first_draw"] == seen["first_draw"] == seen_first["first_draw"]


def test_a_killed_zygote_costs_only_a_fresh_start_and_the_limits_are_each_tasks_own(hand_in):
    with WorkerZygote(60, 600) as zygote:
        killer = _worker(zygote, hand_in)
        try:
            killer.defs.probe("kill the zygote")  # the sandbox ends with it, and this worker too, soon or at once
        except ProtocolError:
            pass
        killer.close()
        after = _worker(zygote, hand_in)
        assert isinstance(after.process, sandbox.SandboxProcess)  # started afresh, and it works
        assert after.defs.probe("look")["files"] == []
        after.close()

    with WorkerZygote(60, 600) as zygote:
        spinner = _worker(zygote, hand_in, cpu_seconds=2)
        with pytest.raises(ProtocolError, match="more than the grader's 2 s of CPU time"):
            spinner.defs.probe("spin")
        spinner.close()
        sleeper = _worker(zygote, hand_in, wall_seconds=5)
        with pytest.raises(ProtocolError, match="did not finish within the grader's 5 s"):
            sleeper.defs.probe("sleep")
        sleeper.close()
        last = _worker(zygote, hand_in)
        assert isinstance(last.process, ForkedWorker) and last.defs.probe("look")["sleeping"] == 0
        last.close()
