"""Starting, forking and ending the worker a harness talks to: fresh in the sandbox, forked by a notebook's zygote.

A fresh worker (:func:`started_worker`) runs :mod:`autograder.grading.worker` in
:mod:`autograder.grading.sandbox` (or, the instructor's choice, as a separate user or a
plain child); a :class:`WorkerZygote` is one sandboxed Python per hand-in notebook that has
imported torch (:mod:`autograder.grading.zygote`), and a :class:`ForkedWorker` is the
harness's handle on a worker it forked. Every one has the task's own limits.
"""

from __future__ import annotations

import math
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from autograder.grading import sandbox
from autograder.grading.wire import json_line, parsed_line
from autograder.course.paths import ROOT, TORCH_QUICK_IMPORT, tool_env

WORKER = Path(__file__).resolve().parent / "worker.py"
PROTOCOL = Path(__file__).resolve().parent / "protocol.py"
ZYGOTE = Path(__file__).resolve().parent / "zygote.py"
FLAPPY = ROOT / "flappy"
WORKER_MEMORY = 6 * 1024**3  # address space: torch maps about 0.7 GB before any work, training a few more
WORKER_PROCESSES = 64  # threads count too: torch's pools, numpy's
SCRATCH_BYTES = 256 * 1024**2  # its scratch folder is this much memory, not the grading machine's disk
# How long a harness waits for the zygote to fork its worker (the zygote may still be importing torch)
# before it starts a fresh worker instead; and for the status of a worker it killed.
ZYGOTE_ANSWER_SECONDS = 30
# How long a zygote has to report a worker it was told to kill; past it the harness kills the zygote's whole
# sandbox (a student's code may have stopped the zygote), and the notebook's later tasks start fresh workers.
ZYGOTE_KILL_SECONDS = 5


class Closing:
    """``with`` for a thing that has ``close()``."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _worker_env(threads: int) -> dict:
    return {"OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads), "PYTHONWARNINGS": "ignore",
            "MPLBACKEND": "Agg", **TORCH_QUICK_IMPORT}


def _worker_limits(cpu_seconds: int, wall_seconds: float) -> "sandbox.Limits":
    return sandbox.Limits(memory_bytes=WORKER_MEMORY, cpu_seconds=cpu_seconds, scratch_bytes=SCRATCH_BYTES,
                          processes=WORKER_PROCESSES, file_bytes=64 * 1024**2, output_bytes=64 * 1024,
                          wall_seconds=wall_seconds)


def _worker_argv(threads: int, worker: Path = WORKER) -> list[str]:
    return [sys.executable, "-I", str(worker), "--threads", str(threads)]


def started_worker(scratch: Path, sandboxed: bool, cpu_seconds: int, wall_seconds: float, threads: int):
    """A fresh worker process: in the sandbox, or (the instructor's choice) as a separate user or a plain child."""
    argv = _worker_argv(threads)
    env = _worker_env(threads)
    if sandboxed:
        return sandbox.start(argv, scratch=scratch, read_only=[FLAPPY, WORKER, PROTOCOL],
                             limits=_worker_limits(cpu_seconds, wall_seconds), env=env)
    if sandbox.separate_user():
        from autograder.grading import separate_user

        # The worker's files as the sandbox shows them, copied where the separate user may read them (it may not
        # read the grader's own folders).
        kit = separate_user.worker_files((FLAPPY, WORKER, PROTOCOL), ROOT)
        return separate_user.start(_worker_argv(threads, kit / WORKER.relative_to(ROOT)), scratch=scratch,
                                   limits=_worker_limits(cpu_seconds, wall_seconds), env=env)
    # The instructor's explicit choice; every result says so (sandbox.UNSANDBOXED_NOTE)
    process = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               cwd=scratch, env=tool_env(**env), start_new_session=True)
    # The CPU limit is the one that decides (autograder.course.tasks), with or without the sandbox; the
    # memory limit replaces the harness's own, which the worker inherited.
    try:
        resource.prlimit(process.pid, resource.RLIMIT_CPU, (cpu_seconds, cpu_seconds + 1))
        resource.prlimit(process.pid, resource.RLIMIT_AS, (WORKER_MEMORY, WORKER_MEMORY))
    except ProcessLookupError:
        pass  # it ended already: load() reports how
    return process


class WorkerZygote(Closing):
    """The sandboxed zygote of one hand-in notebook's workers (:mod:`autograder.grading.zygote`); close it (or ``with``).

    ``path`` is its listening socket, in a folder of this process's that no sandbox sees,
    and ``identity`` names its sandbox's process (``PID:START``, the start time telling it
    from a later process of the same number): a harness given both
    (``SandboxedWorker(..., zygote=path, zygote_identity=identity)``) gets its worker
    forked there instead of started afresh, and kills that sandbox where the zygote stops
    answering. ``cpu_seconds`` and ``wall_seconds`` bound the zygote and every worker it
    forks (each worker then takes its own task's, lower, CPU limit); the scratch folder is
    one for the notebook, emptied between tasks.
    """

    def __init__(self, cpu_seconds: int, wall_seconds: float, threads: int = 1):
        self._folder = Path(tempfile.mkdtemp(prefix="zygote-"))
        self._scratch = self._folder / "scratch"
        self._scratch.mkdir()
        self.path = str(self._folder / "socket")
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            listener.bind(self.path)
            listener.listen(4)
            backstop = math.ceil(wall_seconds + sandbox.BACKSTOP_SECONDS)
            argv = _worker_argv(threads) + ["--zygote", str(listener.fileno()), "--backstop", str(backstop)]
            # With this end closed below, only the sandbox holds the listening socket (the zygote, and the bwrap
            # processes above it, which no student code may trace): once it is gone a harness's connection is
            # refused. No `timeout` above the zygote: it would hold the socket too, and be traceable.
            self.process = sandbox.start(argv, scratch=self._scratch, read_only=[FLAPPY, WORKER, PROTOCOL, ZYGOTE],
                                         limits=_worker_limits(cpu_seconds, wall_seconds), env=_worker_env(threads),
                                         pass_fds=[listener.fileno()], backstop=False)
            self.identity = f"{self.process.pid}:{_start_time(self.process.pid)}"
        except BaseException:
            shutil.rmtree(self._folder, ignore_errors=True)
            raise
        finally:
            listener.close()

    def close(self) -> None:
        if self._folder is None:
            return
        with self.process:  # kills the whole sandbox, closes its pipes and reaps it
            pass
        shutil.rmtree(self._folder, ignore_errors=True)
        self._folder = None



def _start_time(pid: int) -> int:
    """When process ``pid`` started (clock ticks since boot): with its number, it names one process for good."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat[stat.rindex(")") + 2:].split()[19])


def _zygote_process(identity: str) -> int:
    """A pidfd of the zygote's sandbox named by ``identity`` (``PID:START``); ``OSError`` where it is not that one."""
    pid, start = (int(part) for part in identity.split(":"))
    pidfd = os.pidfd_open(pid)
    try:
        if _start_time(pid) != start:
            raise ProcessLookupError(f"process {pid} is not the zygote's sandbox any more")
    except BaseException:
        os.close(pidfd)
        raise
    return pidfd


class ForkedWorker:
    """A task's worker forked by a :class:`WorkerZygote`, with what :class:`SandboxedWorker` uses of a ``Popen``.

    Made in two steps, so that the zygote forks while the harness starts up: the order is
    sent now, and :meth:`forked` waits for the worker. The harness keeps the wall limit
    itself (a thread kills the worker at ``wall_seconds``); the CPU limit is the worker's
    own, and its exit status comes from the zygote. Both steps raise ``OSError`` where the
    zygote cannot be reached or does not fork within :data:`ZYGOTE_ANSWER_SECONDS`.
    """

    output_exceeded = False  # the worker's output goes nowhere: the zygote's sandbox bounds it

    def __init__(self, path: str, identity: str, cpu_seconds: int, wall_seconds: float):
        self.returncode = self.pid = self.stdin = self.stdout = self._replies = None
        self.timed_out = False
        self._wall_seconds = wall_seconds
        self._ended = threading.Event()
        try:
            self._sandbox = _zygote_process(identity)  # checked now, while the grader holds it
        except ValueError as error:
            raise OSError(f"the zygote's process came as {identity!r}") from error
        self._control = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._stream, theirs = socket.socketpair()
        try:
            self._control.settimeout(ZYGOTE_ANSWER_SECONDS)
            self._control.connect(path)
            order = {"cpu_seconds": cpu_seconds, "memory_bytes": WORKER_MEMORY}
            socket.send_fds(self._control, [json_line(order).encode()], [theirs.fileno()])
        except BaseException:
            self.abandon()
            raise
        finally:
            theirs.close()

    def forked(self) -> None:
        """Wait for the zygote's word that the worker runs; then the streams and the wall limit are on."""
        try:
            self._replies = self._control.makefile("rb")
            started = parsed_line(self._replies.readline(4096))
            if not isinstance(started, dict) or not isinstance(started.get("pid"), int):
                raise OSError("the zygote did not fork a worker")
        except (OSError, ValueError) as error:
            if isinstance(error, TimeoutError):
                self._kill_the_zygote()  # silent: the notebook's later tasks need not wait for it too
            self.abandon()
            raise OSError(f"no worker from the zygote: {error}") from None
        self.pid = started["pid"]
        self._control.settimeout(None)
        self.stdin, self.stdout = self._stream.makefile("wb"), self._stream.makefile("rb")
        threading.Thread(target=self._read_the_status, daemon=True).start()
        threading.Thread(target=self._watch_clock, daemon=True).start()

    def abandon(self) -> None:
        """Close this end without a worker (the zygote kills a child whose harness went away)."""
        for end in (self._replies, self._stream, self._control):
            if end is not None:
                end.close()
        os.close(self._sandbox)  # kept open otherwise, for the harness's lifetime: one task

    def _kill_the_zygote(self) -> None:
        """SIGKILL the zygote's sandbox (its launcher: bwrap's --die-with-parent takes the rest)."""
        try:
            signal.pidfd_send_signal(self._sandbox, signal.SIGKILL)
        except OSError:
            pass  # ended already

    def _read_the_status(self) -> None:
        try:
            ended = parsed_line(self._replies.readline(4096))
            status = ended.get("status") if isinstance(ended, dict) else None
        except (OSError, ValueError):
            status = None
        # No status: the zygote died or was stopped, and the worker with it or not; either way it is lost.
        self.returncode = status if isinstance(status, int) else -signal.SIGKILL
        self._ended.set()
        for end in (self._replies, self._control, self._stream):
            end.close()

    def _watch_clock(self) -> None:
        if not self._ended.wait(self._wall_seconds):
            self.timed_out = True
            self.kill()

    def poll(self):
        return self.returncode

    def wait(self, timeout: float | None = None):
        """The exit status; where the zygote says nothing within ``timeout`` (or :data:`ZYGOTE_ANSWER_SECONDS`), lost."""
        if not self._ended.wait(ZYGOTE_ANSWER_SECONDS if timeout is None else timeout):
            if timeout is not None:
                raise subprocess.TimeoutExpired("worker", timeout)
            self._kill_the_zygote()  # the status reader then ends, saying the worker was lost
            self._ended.wait(5)
        return self.returncode

    def kill(self) -> None:
        """Tell the zygote to kill the worker; kill the zygote's sandbox where it has not within ZYGOTE_KILL_SECONDS."""
        try:
            self._control.sendall(b"kill\n")
        except OSError:
            pass
        try:
            self._stream.shutdown(socket.SHUT_RDWR)  # the harness's reads end now, whatever the zygote does
        except OSError:
            pass

        def unless_it_answers():
            if not self._ended.wait(ZYGOTE_KILL_SECONDS):
                self._kill_the_zygote()

        threading.Thread(target=unless_it_answers, daemon=True).start()
