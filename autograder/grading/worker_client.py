"""The worker's client, in the harness: the student's definitions as proxies of a sandboxed worker.

One job: hand the worker (started by :mod:`autograder.grading.workers`) the notebook as text,
and give the checks ``defs``, a stand-in whose attributes and calls are requests over
the pipe (:mod:`autograder.grading.protocol`). The checks, their probe networks and known
schedules, the environment, the episode counting and the scores all stay in this
process; the worker only ever runs the student's code on values sent to it, and what
it sends back is data (JSON and numeric arrays) or the number of an object of its own.

What the worker may do with an object the harness hands it (a probe network, a
schedule, a stand-in policy) is narrow: read its public data attributes (as copies),
reach the modules and schedules it holds, and call it or its ``forward``,
``interpolate`` and ``sample``. So a probe records the calls the student's code made,
a stand-in's gradient is the one backpropagation brought, and nothing of the harness
can be changed from over there: no ``register_forward_hook``, no ``load_state_dict``,
no ``__globals__``.

Nothing the worker sends may cost this process more than the task: one message holds
at most :data:`FROM_WORKER_MAX_MESSAGE` bytes (a larger one is read past and refused), a
call of a grader's object carries tensors of the batch the check handed over (else it
is refused, and nothing is recorded), and a task's worker may make at most
:data:`MAX_REQUESTS_SERVED` requests carrying :data:`MAX_BYTES_SERVED` bytes in all;
past that the harness stops serving it and the task's remaining checks fail saying why.
"""

from __future__ import annotations

import functools
import inspect
import math
import os
import shutil
import signal
import subprocess
import tempfile
from dataclasses import asdict
from pathlib import Path

from autograder.grading import sandbox
from autograder.grading.course_cells import course_answer_cells
from autograder.grading.workers import Closing, ForkedWorker, started_worker

CALLABLE_METHODS = frozenset({"forward", "interpolate", "sample"})
# How a worker's end reads at the CPU limit (SIGXCPU; SIGKILL a second later for code that ignores it),
# through the sandbox (which exits with 128 + the signal) or as a plain child (minus the signal).
CPU_LIMIT_STATUSES = (128 + signal.SIGXCPU, -signal.SIGXCPU)
KILLED_STATUSES = (128 + signal.SIGKILL, -signal.SIGKILL)
# What the worker may cost this process. A correct task sends the harness well under a megabyte per
# message (the trained weights are the largest) and makes a few hundred requests of it.
FROM_WORKER_MAX_MESSAGE = 64 * 1024**2
MAX_REQUESTS_SERVED = 10_000
MAX_BYTES_SERVED = 256 * 1024**2
MAX_ARRAYS_PER_CALL = 8


def _is_data(value) -> bool:
    import numpy as np
    import torch

    if value is None or isinstance(value, (bool, int, float, str, torch.Tensor, np.ndarray, np.generic)):
        return True
    if isinstance(value, (list, tuple)):
        return all(_is_data(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, str) and _is_data(v) for k, v in value.items())
    return False


def serve_the_graders_objects(endpoint, op: str, body: dict, codec):
    """Answer the worker's requests about the harness's objects: a narrow set, see the module docstring."""
    from torch import nn

    from autograder.grading.protocol import Proxy

    target = body.get("obj")
    if isinstance(target, Proxy):
        raise TypeError("not an object of the grader's")
    if op == "getattr":
        name = body.get("name")
        if not isinstance(name, str) or not name.isidentifier() or name.startswith("_"):
            raise AttributeError(f"the grader's {type(target).__name__} has no attribute {name!r} for your code")
        value = getattr(target, name)
        if _is_data(value) or isinstance(value, (nn.Module, Proxy)) or _handed_out(value):
            return value
        if inspect.ismethod(value) and value.__self__ is target and name in CALLABLE_METHODS:
            return value
        raise AttributeError(f"your code may not use .{name} of the grader's {type(target).__name__}: "
                             "it may call it, read its data, and reach its model and schedule")
    if op == "call":
        callable_here = isinstance(target, nn.Module) or (
            inspect.ismethod(target) and target.__name__ in CALLABLE_METHODS)
        if not callable_here:
            raise TypeError(f"the grader's {type(target).__name__} cannot be called")
        args, kwargs = body.get("args", []), body.get("kwargs", {})
        if not isinstance(args, list) or not isinstance(kwargs, dict):
            raise TypeError("a call's arguments came in the wrong form")
        # A policy of the grader's that the student's code flies episodes with says how many at once.
        rollout_batches = getattr(target, "rollout_batch", 0) if isinstance(target, nn.Module) else 0
        refuse_unexpected_sizes(target, args, kwargs, endpoint.open_requests, rollout_batches)
        return endpoint.run_recorded(body, codec, lambda: target(*args, **kwargs))
    raise ValueError(f"the worker asked for {str(op)[:40]!r}, which the grader does not serve")


def _called(target) -> str:
    """How a message names a grader's object that the student's code called."""
    if inspect.ismethod(target):
        return f"the grader's {target.__name__}"
    return "the model it was given"


def refuse_unexpected_sizes(target, args, kwargs, open_requests, rollout_batches: int = 0) -> None:
    """Raise :class:`Refused` unless every array of a call fits a batch that the grader handed over.

    The grader's objects take rows of at most one action chunk (``x (B, 20)``, ``state
    (B, 4)``, ``t (B,)``), for a batch ``B`` of the states or actions the check gave the
    student's code; an array of at most one chunk's numbers (a time, a scalar) fits any.
    A check that lets the student's code fly episodes with the grader's policy
    (``rollout_batches``: the check gave ``n`` states and lets episodes of up to ``n``
    run side by side) admits every batch up to that size.
    """
    import torch

    from autograder.grading.protocol import Refused
    from flappy import ACTION_CHUNK

    arrays = [a for a in _arrays((args, kwargs)) if math.prod(a.shape) > ACTION_CHUNK]
    batches = sorted({shape[0] for shapes in open_requests for shape in shapes if shape})
    expected = (f"in this check the states have a batch of {' or '.join(map(str, batches))}, so it takes "
                "x (B, 20), state (B, 4) and t (B,) of that batch B" if batches else
                "this check gave your code no batch of states")
    if len(arrays) > MAX_ARRAYS_PER_CALL:
        raise Refused(f"your code called {_called(target)} with {len(arrays)} arrays; {expected}")
    for array in arrays:  # each has at least one axis: a 0-d array holds one number
        rows = array.shape[0]
        fits = rows in batches or 1 <= rows <= rollout_batches
        if not fits or math.prod(array.shape) > rows * ACTION_CHUNK:
            kind = "tensor" if isinstance(array, torch.Tensor) else "array"
            raise Refused(f"your code called {_called(target)} with a {kind} of shape {tuple(array.shape)}, "
                          f"which the grader refuses: {expected}")


def _arrays(value) -> list:
    import numpy as np
    import torch

    from autograder.grading.protocol import leaves

    return leaves(value, (torch.Tensor, np.ndarray))


class SandboxedWorker(Closing):
    """A worker process for one notebook; after :meth:`load`, ``defs`` are its definitions. Close it (or ``with``).

    Starting it imports nothing heavy here, so that the worker's own start-up (Python,
    torch) runs while the harness's does.
    """

    def __init__(self, cpu_seconds: int, wall_seconds: float, threads: int = 1, zygote: str | None = None,
                 zygote_identity: str | None = None):
        self.cpu_seconds, self.wall_seconds = cpu_seconds, wall_seconds
        self.endpoint = self.defs = None
        self.requests_served = self.bytes_served = 0
        self._scratch = Path(tempfile.mkdtemp(prefix="worker-"))
        self.sandboxed = not sandbox.unsandboxed()
        self.process = None
        self._threads = threads
        if zygote and zygote_identity and self.sandboxed:
            try:
                self.process = ForkedWorker(zygote, zygote_identity, cpu_seconds, wall_seconds)
            except OSError:
                pass  # the zygote is gone (a student's code may have killed it): a fresh worker
        if self.process is None:
            self.process = started_worker(self._scratch, self.sandboxed, cpu_seconds, wall_seconds, threads)

    def _forked_or_fresh(self) -> None:
        """A forked worker once the zygote has forked it; a fresh one where the zygote is gone or silent."""
        if isinstance(self.process, ForkedWorker) and self.process.pid is None:
            try:
                self.process.forked()
            except OSError:
                self.process = started_worker(self._scratch, self.sandboxed, self.cpu_seconds, self.wall_seconds,
                                               self._threads)

    def load(self, notebook: Path) -> "SandboxedWorker":
        """Send the notebook's text; the worker runs its answer cells, as the kernel runs them."""
        from autograder.grading.protocol import Endpoint

        self._forked_or_fresh()
        self.endpoint = Endpoint(self.process.stdout, self.process.stdin, self._serve, explain=self._why_it_ended,
                                 max_message=FROM_WORKER_MAX_MESSAGE)
        name = Path(notebook).name
        text = Path(notebook).read_text(encoding="utf-8")
        cells = {grade_id: list(names) for grade_id, names in course_answer_cells(name).items()}
        loaded, _ = self.endpoint.request("load", {"name": name, "text": text, "course_cells": cells})
        self.defs = graded_definitions_class()(self.endpoint, loaded._number)
        return self

    def _why_it_ended(self, message: str) -> str:
        """What to tell the student when the pipe broke: the worker's limit, its death, or the protocol."""
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            return f"the grader stopped talking to your code: it broke the grader's protocol ({message})"
        if getattr(self.process, "timed_out", False):
            return (f"your code did not finish within the grader's {self.wall_seconds:g} s for this task: "
                    "does it wait for something that never comes?")
        if getattr(self.process, "output_exceeded", False):
            return "your code printed more than the grader keeps"
        status = self.process.returncode
        if status in CPU_LIMIT_STATUSES:
            return (f"your code used more than the grader's {self.cpu_seconds:g} s of CPU time for this task: "
                    "does a loop of yours never end?")
        if status in KILLED_STATUSES:
            return (f"the process running your code was killed (exit status {status}): more than the grader's "
                    f"{self.cpu_seconds:g} s of CPU time for this task, more memory than it allows, or a kill "
                    "of its own")
        return (f"the process running your code ended early (exit status {status}: os._exit, exit(), "
                "a crash, or more memory than the grader allows)")

    def _serve(self, op: str, body: dict, codec):
        from autograder.grading.protocol import ProtocolError

        self.requests_served += 1
        self.bytes_served += sum(len(buffer) for buffer in codec.buffers)
        if self.requests_served > MAX_REQUESTS_SERVED or self.bytes_served > MAX_BYTES_SERVED:
            # The worker waits for this reply, so no later request could be told apart from it: stop here.
            self.endpoint.broken = (
                "your code called the objects it was given more than the grader serves in one task "
                f"({MAX_REQUESTS_SERVED} requests, {MAX_BYTES_SERVED // 1024**2} MiB of arguments in all), so the "
                "grader stopped grading it: call the model once per Euler step, with the check's own batch")
            self.process.kill()
            raise ProtocolError(self.endpoint.broken)
        return serve_the_graders_objects(self.endpoint, op, body, codec)

    def train(self, recipe: str, mode: str, seed: int, config, demos, weights: bool = False) -> dict:
        """Train in the worker with the student's blanks on ``demos``: ``{"actor", "losses", "weights"}``."""
        from autograder.grading.protocol import ProtocolError, Proxy

        value, _ = self.endpoint.request("train", {
            "recipe": recipe, "mode": mode, "seed": seed, "config": asdict(config), "weights": weights,
            "states": demos.states, "actions": demos.actions, "episode": demos.episode, "demo_seed": demos.seed})
        if not isinstance(value, dict) or not isinstance(value.get("actor"), Proxy):
            raise ProtocolError("the trained policy came back in the wrong form")
        losses = value.get("losses")
        if not isinstance(losses, list) or not all(isinstance(x, float) for x in losses):
            raise ProtocolError("the training losses came back in the wrong form")
        return value

    def flow_policy(self, seed: int, weights: dict):
        """A flow-matching policy in the worker from saved ``weights``, with the student's schedule (a proxy)."""
        from autograder.grading.protocol import ProtocolError, Proxy

        value, _ = self.endpoint.request("flow_policy", {"seed": seed, "weights": weights})
        if not isinstance(value, Proxy):
            raise ProtocolError("the policy came back in the wrong form")
        return value

    def close(self) -> None:
        """End the worker at once: it holds nothing worth a graceful exit, and its teardown costs a second."""
        if self._scratch is None:
            return  # closed already
        if isinstance(self.process, ForkedWorker) and self.process.pid is None:
            self.process.abandon()  # never loaded
        elif self.process.poll() is None:
            if self.sandboxed:
                self.process.kill()  # the whole sandbox, or the forked worker and all it started
            else:
                try:
                    os.killpg(self.process.pid, 9)
                except ProcessLookupError:
                    pass
        for pipe in (self.process.stdin, self.process.stdout):
            try:
                if pipe is not None:
                    pipe.close()
            except OSError:
                pass
        if self.process.pid is not None:
            self.process.wait()
        shutil.rmtree(self._scratch, ignore_errors=True)
        self._scratch = None


@functools.lru_cache(maxsize=None)
def graded_definitions_class():
    """The class of ``SandboxedWorker.defs``, made on first use: the protocol imports torch, this module does not."""
    from autograder.grading.protocol import ProtocolError, Proxy

    class GradedDefinitions(Proxy):
        """The notebook's definitions over there, and the student library's objects built over there for them.

        ``library_object("Expert", rule="upper")`` is an object of the worker's own flappy,
        built from data, for checks that pass it to the student's functions (an expert
        they ask, visited states they label): the student's code gets a real object to
        work on, and the harness still scores only the values that come back.
        """

        __slots__ = ()

        def library_object(self, name: str, **fields):
            value, _ = self._endpoint.request("library", {"name": name, "kwargs": fields})
            if not isinstance(value, Proxy):
                raise ProtocolError("the library object came back in the wrong form")
            return value

    return GradedDefinitions


def _handed_out(value) -> bool:
    """Objects of the kit's probes and checks (a known schedule, say) that a stand-in may hold."""
    module = type(value).__module__ or ""
    return module.startswith(("flappy.probes", "flappy.public_checks"))


def trained_policy(worker: SandboxedWorker, recipe: str, mode: str, seed: int, config, keep_weights: bool = False):
    """Train ``recipe`` ("bc" or "flow") in the worker on the expert's demonstrations, collected here.

    Returns ``(actor, TrainResult, weights)``: ``actor(states (B, 4)) -> (B, 20)`` is a
    proxy for :func:`flappy.rollout.evaluate`, which runs the episodes here and asks
    the worker for one chunk per query; ``weights`` (the velocity net's, for
    ``keep_weights``) are tensors, data like the rest.
    """
    import torch

    from autograder.grading.protocol import ProtocolError
    from flappy import recipes
    from flappy.demos import collect_demos
    from flappy.training import TrainResult

    demos = collect_demos(mode, recipes.DEMO_EPISODES, recipes.DEMO_SEED, progress=False)
    value = worker.train(recipe, mode, seed, config, demos, weights=keep_weights)
    weights = value.get("weights")
    if keep_weights and not (isinstance(weights, dict) and all(isinstance(w, torch.Tensor) for w in weights.values())):
        raise ProtocolError("the trained weights came back in the wrong form")
    return value["actor"], TrainResult(losses=value["losses"]), weights
