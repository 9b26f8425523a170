"""A notebook's worker zygote: one sandboxed Python that has imported torch, forking each task's worker.

Starting a worker costs about 1.5 s of CPU, nearly all of it ``import torch``, and a
notebook's tasks each start one. So the grader starts one zygote per hand-in notebook in
the sandbox (:class:`autograder.grading.harness.WorkerZygote`), which imports what a
worker needs and then, for each task, forks a child that is that task's worker. The
zygote itself never runs a line of the student's: it forks before the child reads the
notebook.

Each child is a task's worker as a freshly started one would be:

* its own CPU and memory limits, set by the child on itself before it reads anything
  (a fork starts with no CPU time spent);
* the scratch folder emptied, and every other process of the sandbox killed, before it
  is forked and again after it ends, so nothing of one task's run reaches the next;
* the random state, modules and settings of the zygote right after its start-up, which
  are those of a fresh worker (nothing before the fork draws a random number);
* the protocol's stream on stdin and stdout: one end of a socket pair made by the task's
  harness, which sends the other end here with its order.

Protocol, per task, on a connection to the listening socket the grader made: the harness
sends one JSON line ``{"cpu_seconds", "memory_bytes"}`` with the worker's stream attached
(SCM_RIGHTS); the zygote answers ``{"pid"}`` once the child runs, and ``{"status"}`` (``-N``
for signal N, as ``subprocess`` says it) once it ended. A line ``kill``, or the connection's
end, kills the child. One task at a time: the tasks of a notebook are graded in turn.

What the student's code can do here: it runs as the same user as the zygote, so it can
kill or stop it, which only makes the notebook's later tasks start fresh workers
(the harness falls back); the zygote is not dumpable, so the code cannot trace it or take
its file descriptors; and what it could say as the zygote would still only be the
student's side speaking, which the harness never believes. This module imports only the
standard library; what it forks is the worker's own code (:mod:`autograder.grading.worker`).
"""

from __future__ import annotations

import ctypes
import json
import os
import resource
import select
import shutil
import signal
import socket
import sys
import time
from pathlib import Path

ORDER_BYTES = 4096
SWEEP_ROUNDS = 200  # of SIGKILL to every process left over; a fork bomb at the sandbox's process limit dies in a few


def serve_as_zygote(listener_fd: int, prepare, serve) -> int:
    """Accept one task at a time on ``listener_fd``; ``prepare()`` once now, ``serve()`` in each child."""
    listener = socket.socket(fileno=listener_fd)
    _not_dumpable()
    scratch = Path.cwd()
    prepare()
    while True:
        try:
            connection, _ = listener.accept()
        except OSError:
            return 0  # the grader closed the course of this notebook
        with connection:
            _one_task(listener, connection, scratch, serve)


def _one_task(listener, connection, scratch: Path, serve) -> None:
    try:
        message, fds, _, _ = socket.recv_fds(connection, ORDER_BYTES, 1)
        order = json.loads(message.decode())
        cpu_seconds, memory_bytes = int(order["cpu_seconds"]), int(order["memory_bytes"])
    except (OSError, ValueError, KeyError, TypeError):
        return
    if len(fds) != 1:
        for fd in fds:
            os.close(fd)
        return
    stream = fds[0]
    if not (_sweep() and _empty(scratch)):
        os.close(stream)  # the harness starts a fresh worker instead
        return
    pid = os.fork()
    if pid == 0:
        _become_the_worker(listener, connection, stream, cpu_seconds, memory_bytes, serve)
    os.close(stream)
    status = None
    try:
        connection.sendall(json.dumps({"pid": pid}).encode() + b"\n")
        status = _until_it_ends(pid, connection)
    except OSError:
        pass
    if status is None:
        os.kill(pid, signal.SIGKILL)
        status = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
    _sweep()
    _empty(scratch)
    try:
        connection.sendall(json.dumps({"status": status}).encode() + b"\n")
    except OSError:
        pass


def _become_the_worker(listener, connection, stream: int, cpu_seconds: int, memory_bytes: int, serve) -> None:
    """In the child: drop the zygote's sockets, take the task's limits and stream, serve. Never returns."""
    code = 70
    try:
        listener.close()
        connection.close()
        resource.setrlimit(resource.RLIMIT_CPU, (cpu_seconds, cpu_seconds + 1))
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
        os.dup2(stream, 0)
        os.dup2(stream, 1)
        os.close(stream)
        import tempfile

        tempfile.tempdir = None  # chosen again, in the emptied scratch folder, as a fresh worker would
        tempfile.gettempdir()
        code = serve()
    except BaseException:  # noqa: BLE001 (the harness reads the end of the stream; nothing here to tell)
        pass
    finally:
        os._exit(code)


def _until_it_ends(pid: int, connection) -> int | None:
    """The child's exit status, or None where the harness said ``kill`` or went away first."""
    pidfd = os.pidfd_open(pid)
    try:
        ready, _, _ = select.select([pidfd, connection], [], [])
        if pidfd in ready:
            return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
        return None  # "kill", or the harness's end: either way the task is over
    finally:
        os.close(pidfd)


def _not_dumpable() -> None:
    """No process of the student's may trace this one or open its file descriptors (prctl PR_SET_DUMPABLE 0)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(4, 0, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_DUMPABLE, 0) failed")


def _ancestors() -> set[int]:
    """This process and the ones above it in the sandbox (bwrap, timeout): the sweep spares them."""
    kept, pid = set(), os.getpid()
    while pid > 0 and pid not in kept:
        kept.add(pid)
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            break
        pid = next((int(line.split()[1]) for line in status.splitlines() if line.startswith("PPid:")), 0)
    return kept


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] not in "ZX"  # a zombie is dead; its parent reaps it


def _sweep() -> bool:
    """SIGKILL every process of the sandbox but this one and its ancestors; True once none is left."""
    kept = _ancestors()
    for _ in range(SWEEP_ROUNDS):
        others = [int(name) for name in os.listdir("/proc") if name.isdigit() and int(name) not in kept]
        others = [pid for pid in others if _alive(pid)]
        if not others:
            return True
        for pid in others:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        time.sleep(0.005)
    return False


def _empty(scratch: Path) -> bool:
    """Remove everything a task left in the scratch folder; True once it is empty."""
    for entry in os.scandir(scratch):
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(entry.path)
            else:
                os.unlink(entry.path)
        except OSError:
            pass
    return not any(os.scandir(scratch))


if __name__ == "__main__":
    sys.exit("run by autograder.grading.worker --zygote")
