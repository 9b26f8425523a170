"""What the student's side may cost the trusted one: bounded messages, calls of the check's sizes, limits of its own.

The wire is shown on two endpoints in one process (the student's side in a thread);
the harness's limits on a real harness process.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import threading
import types

import pytest
import torch
from torch import nn

from autograder.grading import grade
from autograder.grading.worker_client import serve_the_graders_objects
from autograder.grading.protocol import Endpoint, Proxy
from autograder.course.paths import P2_NOTEBOOK as P2
from autograder.course.paths import SOURCE_DIR
from autograder.course.tasks import TASKS


class _Pair:
    """A student's side serving ``functions`` in a thread, and a harness side taking at most ``max_message``."""

    def __init__(self, functions: dict, max_message: int):
        harness_in, student_out = os.pipe()
        student_in, harness_out = os.pipe()
        namespace = types.SimpleNamespace(**functions)

        def serve(op, body, codec):
            if op == "namespace":
                return namespace
            if op == "getattr":
                return getattr(body["obj"], body["name"])
            target, args, kwargs = body["obj"], body["args"], body["kwargs"]
            return self.student.run_recorded(body, codec, lambda: target(*args, **kwargs))

        self.student = Endpoint(os.fdopen(student_in, "rb"), os.fdopen(student_out, "wb"), serve,
                                share_rng=False, student_side=True)
        self.harness = Endpoint(os.fdopen(harness_in, "rb"), os.fdopen(harness_out, "wb"),
                                lambda op, body, codec: serve_the_graders_objects(self.harness, op, body, codec),
                                share_rng=False, max_message=max_message)
        threading.Thread(target=self.student.serve_forever, daemon=True).start()

    def definitions(self) -> Proxy:
        return self.harness.request("namespace", {})[0]


class Recording(nn.Module):
    """The grader's model: records the shapes it was called with."""

    def __init__(self):
        super().__init__()
        self.shapes = []

    def forward(self, x, state, t):
        self.shapes.append(tuple(x.shape))
        return torch.zeros_like(x)


def _refusals(call):
    """``call()``'s message when it was refused, else None."""
    try:
        call()
    except Exception as error:
        return getattr(error, "student_description", None) or str(error)
    return None


def test_calls_of_other_sizes_are_refused_before_the_model_sees_them_and_the_connection_holds():
    def sample(model, state):
        batch = state.shape[0]
        tau = torch.zeros(batch)
        return [_refusals(lambda: model(torch.zeros(300_000, 20), torch.zeros(300_000, 4), torch.zeros(300_000))),
                _refusals(lambda: model(torch.zeros(batch + 1, 20), state, tau)),
                _refusals(lambda: model(torch.zeros(batch, 20 * 20), state, tau)),
                _refusals(lambda: model(torch.zeros(batch, 20), state, tau)),
                _refusals(lambda: model(torch.zeros(batch, 20), state, torch.tensor(0.5)))]

    model = Recording()
    huge, other_batch, long_rows, right, scalar_time = _Pair({"sample": sample}, 1024**2).definitions().sample(
        model, torch.rand(5, 4))
    assert "MiB in one message, more than the 1 MiB it takes" in huge
    assert other_batch == ("your code called the model it was given with a tensor of shape (6, 20), which the "
                           "grader refuses: in this check the states have a batch of 5, so it takes x (B, 20), "
                           "state (B, 4) and t (B,) of that batch B")
    assert "shape (5, 400)" in long_rows
    assert right is None and scalar_time is None
    assert model.shapes == [(5, 20), (5, 20)]  # the refused calls were never made


def test_a_result_too_large_or_of_a_dtype_the_wire_cannot_carry_is_refused_and_the_connection_holds():
    defs = _Pair({"big": lambda: torch.zeros(1024, 1024), "complex": lambda: torch.zeros(3, dtype=torch.complex64),
                  "small": lambda: torch.ones(3)}, 1024**2).definitions()
    assert "sent the grader 4 MiB in one message" in _refusals(defs.big)
    assert "cannot take (a tensor of dtype torch.complex64 cannot be sent)" in _refusals(defs.complex)
    assert torch.equal(defs.small(), torch.ones(3))


def test_the_harness_runs_under_its_own_memory_and_cpu_limits():
    child = subprocess.Popen(["sleep", "60"])
    try:
        _, hard = resource.prlimit(child.pid, resource.RLIMIT_AS)
        grade._limit_the_harness(child.pid, 123)
        assert resource.prlimit(child.pid, resource.RLIMIT_AS) == (grade.HARNESS_MEMORY, hard)
        assert resource.prlimit(child.pid, resource.RLIMIT_CPU) == (123, 128)
    finally:
        child.kill()
        child.wait()
    task = TASKS["test_fm_hard"]
    assert grade.harness_cpu_seconds(task) > task.cpu_seconds  # its checks' own work comes on top


def test_a_harness_ended_by_its_cpu_limit_scores_zero_saying_so_and_the_other_tasks_go_on(monkeypatch):
    limit, harnesses = grade._limit_the_harness, []

    def first_at_its_limit(pid, cpu_seconds):  # the first harness gets what the kernel sends at the CPU limit
        harnesses.append(pid)
        if len(harnesses) == 1:
            os.kill(pid, signal.SIGXCPU)
        else:
            limit(pid, cpu_seconds)

    monkeypatch.setattr(grade, "_limit_the_harness", first_at_its_limit)
    results = grade.grade_notebook(SOURCE_DIR / P2, ["test_fm_sample", "test_fm_loss"])
    assert results["test_fm_sample"].points == 0
    assert results["test_fm_sample"].messages == [
        "checking your code took the grader more than its 240 s of CPU time for this task, so the task scores "
        "zero: does your code call the objects it was given far more often than the task needs?"]
    assert (results["test_fm_loss"].points, results["test_fm_loss"].messages) == (3, [])


@pytest.mark.parametrize("error", [MemoryError(), RuntimeError("DefaultCPUAllocator: can't allocate memory")])
def test_the_harness_running_out_of_memory_is_said_to_be_the_graders_limit(error):
    from autograder.grading.pytest_plugin import student_message

    message = student_message(types.SimpleNamespace(value=error))
    assert message.startswith(f"checking your code took the grader more than its {grade.HARNESS_MEMORY // 1024**3} "
                              "GiB of memory")
    described = MemoryError()
    described.student_description = "your code raised MemoryError (line 3 of p2_flow_matching.ipynb cell fm_loss)"
    assert student_message(types.SimpleNamespace(value=described)) == described.student_description
    assert "GiB of memory" in grade._why_the_harness_ended(TASKS["test_fm_sample"], 1, "Traceback\nMemoryError")
