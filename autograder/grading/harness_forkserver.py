"""The harness server: start each task's harness by forking a process that has already imported torch and pytest.

Importing torch costs about 2.5 s of CPU; every task's harness (pytest with
:mod:`autograder.grading.pytest_plugin`) needs it, and a grading run starts one harness per
task. So a grading process starts one *harness server* (``python -c``, in an empty
folder of its own, with the grader's environment), which imports torch, pytest and
the grader's side once and then, for each task, forks a child that runs ``pytest.main``
with the task's arguments. The child is a fresh process as before: its own working
folder, environment, output file and exit status, and the limits the grader sets on
it from outside (:func:`autograder.grading.grade._limit_the_harness`) before it runs a
line: it waits for the grader's word after that. The server itself computes nothing
but the warm-ups a task asks for (:data:`WARM_UPS`, once each; no torch threads exist
when it forks) and runs no student code; the student's code runs, as before, in the
sandboxed worker the harness starts.

Where the server cannot be started or stops answering, the task's harness is started
as a plain ``python -m pytest`` process instead: slower, the same grade.

Protocol (JSON lines): the grader sends ``{"args", "env", "cwd", "output", "warm"}``; the
server answers ``{"pid"}``; the grader limits that process and sends ``"go"``; the
server answers ``{"status"}`` when the child ended (``-N`` for signal N, as
``subprocess`` reports it).
"""

from __future__ import annotations

import atexit
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass

from autograder.grading.wire import json_line, parsed_line

# What every harness imports; the check modules themselves are imported fresh in each child.
PRELOAD = ("torch", "numpy", "pytest", "autograder.grading.pytest_plugin", "autograder.grading.worker_client",
           "autograder.grading.protocol", "autograder.grading.training_cache", "flappy.public_checks",
           "flappy.rollout", "flappy.probes", "flappy.recipes")


def _warm_the_meta_device() -> None:
    import torch

    _ = torch.empty(1, device="meta") + 1


# What a task's order may ask the server to do once before forking (and every later harness inherits):
# the meta device's first operation costs 1.5 to 2 s of CPU, and only some checks use it.
WARM_UPS = {"meta": _warm_the_meta_device}
# How long the server may take to say it reaped a harness killed past its wall limit before it counts as out of step.
REAP_ANSWER_SECONDS = 30


@dataclass
class HarnessRun:
    status: int | None  # the exit status (-N for signal N); None when it ran past the wall limit
    output: str  # its stdout and stderr


def _child(order: dict, go: int) -> None:
    """The harness: wait for the grader's word, then run pytest as ``python -m pytest`` would. Never returns."""
    code = 70
    try:
        if os.read(go, 1) != b"g":  # the grader or the server went away before limiting this process
            os._exit(1)
        os.close(go)
        output = os.open(order["output"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        quiet = os.open(os.devnull, os.O_RDONLY)
        os.dup2(quiet, 0)
        os.dup2(output, 1)
        os.dup2(output, 2)
        os.chdir(order["cwd"])
        os.environ.clear()
        os.environ.update(order["env"])
        import pytest

        code = int(pytest.main(order["args"]))
    except BaseException:  # noqa: BLE001 (whatever ended it, the grader reads the traceback in the output)
        import traceback

        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001
                pass
        os._exit(code)


def serve() -> None:
    """The server's loop: one order at a time, until the grader closes its end."""
    for name in PRELOAD:
        __import__(name)
    replies = sys.stdout
    replies.write(json_line({"ready": True}))
    replies.flush()
    warmed = set()
    for line in sys.stdin:
        order = parsed_line(line)
        for name in order.get("warm", ()):
            if name not in warmed:
                WARM_UPS[name]()
                warmed.add(name)
        go_read, go_write = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(go_write)
            _child(order, go_read)
        os.close(go_read)
        replies.write(json_line({"pid": pid}))
        replies.flush()
        if sys.stdin.readline().strip() == "go":
            os.write(go_write, b"g")
        os.close(go_write)
        _, status = os.waitpid(pid, 0)
        replies.write(json_line({"status": os.waitstatus_to_exitcode(status)}))
        replies.flush()


class _Server:
    """The grader's end of one harness server."""

    def __init__(self, env: dict):
        self.folder = tempfile.mkdtemp(prefix="harness-server-")
        self.process = subprocess.Popen(
            [sys.executable, "-c", "from autograder.grading.harness_forkserver import serve; serve()"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=self.folder, env=env,
            text=True, bufsize=1)
        self.ready = False

    def _reply(self, deadline: float | None) -> dict | None:
        """The server's next line, or None where it ended or ``deadline`` (``time.monotonic``) passed."""
        wait = None if deadline is None else max(0.0, deadline - time.monotonic())
        if not select.select([self.process.stdout], [], [], wait)[0]:
            return None
        line = self.process.stdout.readline()
        return parsed_line(line)

    def run(self, args: list[str], env: dict, cwd: str, limit, timeout: float, warm=()) -> HarnessRun | None:
        """The harness of one task; None where the server failed, and the task is to start again elsewhere.

        After None the server is out of step with this end: :func:`run_harness` replaces it.
        """
        if not self.ready:
            self.ready = bool(self._reply(None))
            if not self.ready:
                return None
        output = os.path.join(cwd, ".harness-output")
        try:
            self.process.stdin.write(json_line({"args": args, "env": env, "cwd": cwd, "output": output,
                                                "warm": list(warm)}))
            started = self._reply(None)
        except (BrokenPipeError, OSError, ValueError):
            return None
        if not started:
            return None
        try:
            limit(started["pid"])
            self.process.stdin.write("go\n")
        except (BrokenPipeError, OSError, ValueError):
            _kill(started["pid"])
            return None
        except BaseException:  # the caller's limit failed: the harness must not run unlimited
            _kill(started["pid"])
            self.close()
            raise
        ended = self._reply(time.monotonic() + timeout)
        if ended is None:
            _kill(started["pid"])
            if not self.alive():  # the server died under it: the task starts again elsewhere
                return None
            # Past the wall limit: the server reaps it and says so; a server that stays silent is out of step,
            # and the next task gets another.
            if self._reply(time.monotonic() + REAP_ANSWER_SECONDS) is None:
                self.close()
        try:
            with open(output, encoding="utf-8", errors="replace") as handle:
                text = handle.read()
            os.unlink(output)
        except OSError:
            text = ""
        return HarnessRun(None if ended is None else ended["status"], text)

    def alive(self) -> bool:
        return self.process.poll() is None

    def close(self) -> None:
        try:
            self.process.stdin.close()
        except OSError:
            pass
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
        shutil.rmtree(self.folder, ignore_errors=True)


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


_server: _Server | None = None
_server_lock = threading.Lock()


def run_harness(args: list[str], env: dict, cwd: str, limit, timeout: float, warm=()) -> HarnessRun:
    """Run ``python -m pytest ARGS`` in ``cwd`` with ``env``; ``limit(pid)`` before it starts; kill it after ``timeout`` s.

    Forked from this process's harness server where it answers (one task at a time; a
    second thread meanwhile starts a plain process), else started as a plain process.
    ``warm`` names :data:`WARM_UPS` the server does first, once.
    """
    global _server
    if _server_lock.acquire(blocking=False):
        try:
            if _server is None or not _server.alive():
                if _server is not None:
                    _server.close()
                _server = _Server(env)
            done = _server.run(args, env, cwd, limit, timeout, warm)
            if done is not None:
                return done
            _server.close()
            _server = None
        finally:
            _server_lock.release()
    return _plain_harness(args, env, cwd, limit, timeout)


def _plain_harness(args: list[str], env: dict, cwd: str, limit, timeout: float) -> HarnessRun:
    harness = subprocess.Popen([sys.executable, "-m", "pytest", *args], cwd=cwd, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
    limit(harness.pid)
    try:
        output, _ = harness.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        harness.kill()
        harness.communicate()
        return HarnessRun(None, "")
    return HarnessRun(harness.returncode, output)


def close() -> None:
    """Stop this process's harness server (it also stops when this process ends)."""
    global _server
    with _server_lock:
        if _server is not None:
            _server.close()
            _server = None


atexit.register(close)
