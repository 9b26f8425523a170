"""A notebook's workers forked by one zygote are each what a freshly started worker is.

Each test loads a P2 hand-in whose answer cell also defines ``probe(action)``, which runs
in the worker (the student's side) and reports what it finds there as data.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from autograder.course.bugs import ALL
from autograder.grading import sandbox
from autograder.grading.worker_client import SandboxedWorker
from autograder.grading.workers import ForkedWorker, WorkerZygote
from autograder.grading.protocol import ProtocolError

PROBE = r'''
import ctypes as _ctypes, os as _os, platform as _platform, resource as _resource, signal as _signal
import subprocess as _subprocess, sys as _sys, time as _time
import flappy as _flappy

# Runs on in a thread after its first thread ended, which makes the process read as a zombie.
_UNDEAD = f"""
import ctypes, threading, time
def mark():
    while True:
        open("still-here", "w").close()
        time.sleep(0.02)
threading.Thread(target=mark).start()
time.sleep(0.2)
ctypes.CDLL(None).syscall({93 if _platform.machine() == "aarch64" else 60}, 0)  # SYS_exit: this thread only
"""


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
        undead = _subprocess.Popen([_sys.executable, "-I", "-c", _UNDEAD])
        _flappy.LEFT_BEHIND = True
        if _ctypes.CDLL(None).shmget(0, 4096, 0o1600) < 0:  # IPC_PRIVATE, IPC_CREAT | 0600
            raise OSError("no shared memory")
        for _ in range(500):
            state = open(f"/proc/{undead.pid}/stat").read()
            if _os.path.exists("still-here") and state[state.rindex(")") + 2] == "Z":
                return None
            _time.sleep(0.02)
        raise RuntimeError("the undead process did not come to read as a zombie")
    if action == "renice the zygote":  # settings it would pass on to the next task's worker
        _resource.prlimit(_os.getppid(), _resource.RLIMIT_NOFILE, (777, _resource.getrlimit(_resource.RLIMIT_NOFILE)[1]))
        return None
    if action == "be traced":  # by a process of its own, which hides the worker's end from the zygote
        libc = _ctypes.CDLL(None, use_errno=True)
        libc.prctl(4, 1, 0, 0, 0)  # PR_SET_DUMPABLE: traceable again
        worker, attached = _os.getpid(), _os.pipe()
        if _os.fork() == 0:
            libc.ptrace(16, worker, None, None)  # PTRACE_ATTACH: the worker stops
            _os.waitpid(worker, 0)
            libc.ptrace(7, worker, None, None)  # PTRACE_CONT
            _os.write(attached[1], b"x")
            _time.sleep(1000)
        _os.read(attached[0], 1)
        return None
    if action == "stop the zygote":
        _os.kill(_os.getppid(), _signal.SIGSTOP)
        return None
    if action == "kill the zygote":
        _os.kill(_os.getppid(), _signal.SIGKILL)
        return None
    if action == "spin":
        while True:
            pass
    if action == "sleep":
        _time.sleep(1000)
    _time.sleep(0.2)  # time enough for anything left over to show itself
    try:
        _os.listdir(f"/proc/{_os.getppid()}/fd")
        zygote_fds = "listed"
    except OSError as error:
        zygote_fds = type(error).__name__
    return {"pid": _os.getpid(), "files": sorted(_os.listdir(".")), "left": hasattr(_flappy, "LEFT_BEHIND"),
            "processes": _processes(), "zygote_fds": zygote_fds, "shared_memory": open("/proc/sysvipc/shm").read().splitlines()[1:],
            "cpu_limit": _resource.getrlimit(_resource.RLIMIT_CPU)[0], "tmp": __import__("tempfile").gettempdir(),
            "cwd": _os.getcwd(),
            "open_files": _resource.getrlimit(_resource.RLIMIT_NOFILE)[0]}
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
    return SandboxedWorker(cpu_seconds, wall_seconds, zygote=zygote and zygote.path,
                           zygote_identity=zygote and zygote.identity).load(hand_in)


def test_each_task_gets_a_fresh_worker_forked_with_nothing_of_the_last_one(hand_in):
    with WorkerZygote(120, 600) as zygote:
        first = _worker(zygote, hand_in)
        assert isinstance(first.process, ForkedWorker)
        seen_first = first.defs.probe("look")
        first.defs.probe("leave")
        first.close()
        second = _worker(zygote, hand_in, cpu_seconds=17)
        seen = second.defs.probe("look")
        second.close()
    assert isinstance(second.process, ForkedWorker) and seen["pid"] != seen_first["pid"]
    # No file, process (the one whose first thread ended among them), module state or shared memory of the last task
    assert seen["files"] == [] and not seen["left"] and seen["shared_memory"] == [], seen
    assert seen["processes"] == seen_first["processes"] and "sleep" not in seen["processes"], seen
    # Each its own task's CPU limit, less the zygote's start-up, which a fresh worker spends from its limit
    assert seen_first["cpu_limit"] - seen["cpu_limit"] == 60 - 17 and seen["cpu_limit"] <= 17
    assert seen["zygote_fds"] == "PermissionError", seen  # the zygote is not dumpable
    with _worker(None, hand_in) as fresh:  # where a fresh worker works: its scratch folder, its temporary files
        started = fresh.defs.probe("look")
    assert started["files"] == seen["files"] and started["tmp"] == started["cwd"] and seen["tmp"] == seen["cwd"]


def test_a_killed_stopped_or_reniced_zygote_costs_only_a_fresh_start(hand_in):
    for action in ("kill the zygote", "stop the zygote", "renice the zygote"):
        with WorkerZygote(120, 600) as zygote:
            attacker = _worker(zygote, hand_in)
            try:
                attacker.defs.probe(action)  # a killed zygote's sandbox ends, and this worker with it
            except ProtocolError:
                pass
            attacker.close()  # a stopped one's sandbox is killed when it does not answer
            after = _worker(zygote, hand_in)
            assert isinstance(after.process, sandbox.SandboxProcess), action  # started afresh, and it works
            seen = after.defs.probe("look")
            assert seen["files"] == [] and seen["open_files"] != 777, seen
            after.close()


def test_a_forked_workers_cpu_and_wall_limits_end_it_with_the_usual_messages(hand_in):
    with WorkerZygote(120, 600) as zygote:
        spinner = _worker(zygote, hand_in, cpu_seconds=4)
        with pytest.raises(ProtocolError, match="more than the grader's 4 s of CPU time"):
            spinner.defs.probe("spin")
        spinner.close()
        sleeper = _worker(zygote, hand_in, wall_seconds=5)
        with pytest.raises(ProtocolError, match="did not finish within the grader's 5 s"):
            sleeper.defs.probe("sleep")
        sleeper.close()
        last = _worker(zygote, hand_in)
        assert isinstance(last.process, ForkedWorker) and "sleep" not in last.defs.probe("look")["processes"]
        last.close()


def test_a_zygote_that_cannot_start_leaves_each_task_a_fresh_worker(tmp_path, monkeypatch):
    """A socket path too long for this machine's temporary folder: no zygote, no arguments, no error."""
    import tempfile

    from autograder.course.tasks import tasks_of
    from autograder.grading.grade import NotebookZygote

    deep = tmp_path / ("x" * 120)
    deep.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(deep))
    zygote = NotebookZygote(tasks_of("p2_flow_matching.ipynb"))
    try:
        assert zygote.arguments(zygote.tasks[0]) == [] and zygote.zygote is None
    finally:
        zygote.close()


def test_a_worker_traced_by_its_own_process_is_reaped_and_the_zygote_serves_on(hand_in):
    with WorkerZygote(120, 600) as zygote:
        traced = _worker(zygote, hand_in)
        traced.defs.probe("be traced")
        traced.close()
        after = _worker(zygote, hand_in)
        assert isinstance(after.process, ForkedWorker)  # the zygote reaped it, and forks the next
        assert "sleep" not in after.defs.probe("look")["processes"]
        after.close()
