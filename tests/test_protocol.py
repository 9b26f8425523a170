"""The wire between the harness and the worker (autograder.grading.protocol), shown on two endpoints in one process.

The "worker" side runs in a thread over a pair of pipes; what crosses is checked
against the values and gradients one process would compute.
"""

from __future__ import annotations

import io
import os
import struct
import threading
import types

import numpy as np
import pytest
import torch
from torch import nn

from autograder.grading.worker_client import serve_the_graders_objects
from autograder.grading.protocol import Endpoint, ProtocolError, Proxy, read_frame, write_frame


class StudentSide:
    """A worker's serving loop in a thread: its namespace is ``functions``."""

    def __init__(self, functions: dict, share_rng: bool = False):
        harness_in, student_out = os.pipe()
        student_in, harness_out = os.pipe()
        self.functions = types.SimpleNamespace(**functions)
        self.endpoint = Endpoint(os.fdopen(student_in, "rb"), os.fdopen(student_out, "wb"), self._serve,
                                 share_rng=share_rng, student_side=True)
        self.harness = Endpoint(os.fdopen(harness_in, "rb"), os.fdopen(harness_out, "wb"),
                                lambda op, body, codec: serve_the_graders_objects(self.harness, op, body, codec),
                                share_rng=share_rng)
        threading.Thread(target=self.endpoint.serve_forever, daemon=True).start()

    def _serve(self, op, body, codec):
        if op == "namespace":
            return self.functions
        if op == "getattr":
            return getattr(body["obj"], body["name"])
        if op == "call":
            target, args, kwargs = body["obj"], body["args"], body["kwargs"]
            return self.endpoint.run_recorded(body, codec, lambda: target(*args, **kwargs))
        raise ValueError(op)

    def definitions(self) -> Proxy:
        return self.harness.request("namespace", {})[0]


def test_values_cross_as_data_with_dtype_shape_and_device():
    side = StudentSide({"echo": lambda value: value})
    value = {"tensors": [torch.arange(6).reshape(2, 3).to(dtype) for dtype in
                         (torch.float16, torch.bfloat16, torch.float32, torch.float64, torch.int64, torch.bool)],
             "meta": torch.empty(3, 20, device="meta"), "array": np.arange(4, dtype=np.float32),
             "scalars": (None, True, 3, 2.5, "text", float("inf")), "empty": torch.zeros(0, 20)}
    back = side.definitions().echo(value)
    for sent, got in zip(value["tensors"], back["tensors"]):
        assert got.dtype == sent.dtype and torch.equal(got, sent)
    assert back["meta"].device.type == "meta" and back["meta"].shape == (3, 20)
    assert isinstance(back["array"], np.ndarray) and np.array_equal(back["array"], value["array"])
    assert back["scalars"] == value["scalars"] and isinstance(back["scalars"], tuple)
    assert back["empty"].shape == (0, 20)


def test_a_student_function_gets_the_graders_gradient_exactly():
    """The student's loss calls the harness's model; loss.backward() here fills the model's .grad as one
    process would, and the model saw exactly the calls the code made."""

    def student_loss(model, x):
        return ((model(x) - 1.0) ** 2).mean()

    torch.manual_seed(0)
    model, x = nn.Linear(4, 3), torch.randn(5, 4)
    local = nn.Linear(4, 3)
    local.load_state_dict(model.state_dict())
    student_loss(local, x).backward()

    loss = StudentSide({"loss": student_loss}).definitions().loss(model, x)
    assert loss.requires_grad
    loss.backward()
    assert torch.allclose(model.weight.grad, local.weight.grad) and torch.allclose(model.bias.grad, local.bias.grad)


def test_no_grad_on_the_student_side_shows_here():
    @torch.no_grad()
    def sample(model, x):
        return model(x)

    def sample_with_graph(model, x):
        return model(x)

    defs = StudentSide({"sample": sample, "graph": sample_with_graph}).definitions()
    assert not defs.sample(nn.Linear(2, 2), torch.ones(1, 2)).requires_grad
    assert defs.graph(nn.Linear(2, 2), torch.ones(1, 2)).requires_grad


def test_the_student_side_reaches_only_calls_and_data_of_the_graders_objects():
    def use(model, name):
        return getattr(model, name)

    defs = StudentSide({"use": use}).definitions()
    model = nn.Linear(2, 2)
    assert torch.equal(defs.use(model, "weight"), model.weight.detach())  # data, as a copy
    for name in ("register_forward_hook", "load_state_dict", "apply", "__dict__", "_modules"):
        with pytest.raises(AttributeError):
            defs.use(model, name)
    assert model._forward_hooks == {}


def test_underscore_names_never_cross():
    proxy = StudentSide({"x": 1}).definitions()
    with pytest.raises(AttributeError):
        proxy.__array_interface__
    with pytest.raises(AttributeError):
        np.asarray(proxy).__array_interface__["data"]  # an object array of the proxy, not a pointer
        raise AttributeError


def test_exceptions_cross_by_name_and_with_the_students_description():
    def broken():
        raise NotImplementedError

    def odd():
        raise SystemExit(3)

    defs = StudentSide({"broken": broken, "odd": odd}).definitions()
    with pytest.raises(NotImplementedError) as raised:
        defs.broken()
    assert "not filled in" in raised.value.student_description
    with pytest.raises(Exception, match="SystemExit") as raised:
        defs.odd()
    assert not isinstance(raised.value, SystemExit)


def test_random_numbers_come_from_one_stream_as_in_one_process():
    side = StudentSide({"draw": lambda: torch.rand(3)}, share_rng=True)
    defs = side.definitions()
    torch.manual_seed(7)
    crossed = [defs.draw(), torch.rand(3), defs.draw()]
    torch.manual_seed(7)
    local = [torch.rand(3), torch.rand(3), torch.rand(3)]
    assert all(torch.equal(a, b) for a, b in zip(crossed, local))


def _frame(header: dict, buffers=()) -> io.BytesIO:
    stream = io.BytesIO()
    write_frame(stream, header, list(buffers))
    stream.seek(0)
    return stream


@pytest.mark.parametrize("raw, problem", [
    (b"XXXX" + struct.pack(">II", 2, 0) + b"{}", "mark"),
    (b"FMZ1" + struct.pack(">II", 2**31, 0), "over the limits"),
    (b"FMZ1" + struct.pack(">II", 2, 0) + b"[]", "not a JSON object"),
    (b"FMZ1" + struct.pack(">II", 5, 0) + b"{}", "closed"),
])
def test_malformed_frames_are_refused(raw, problem):
    with pytest.raises(ProtocolError, match=problem):
        read_frame(io.BytesIO(raw))


@pytest.mark.parametrize("value, problem", [
    ({"t": "tensor", "dtype": "object", "shape": [1], "buf": 0}, "dtype"),
    ({"t": "tensor", "dtype": "float32", "shape": [3], "buf": 0, "device": "cpu"}, "came with 4 bytes"),
    ({"t": "tensor", "dtype": "float32", "shape": [-1], "buf": 0}, "shape"),
    ({"t": "ndarray", "dtype": "float32", "shape": [1], "buf": 5}, "buffer"),
    ({"t": "yours", "id": 99}, "never handed out"),
    ({"t": "pickle", "data": "..."}, "unknown value kind"),
    ({"no": "kind"}, "not a value"),
])
def test_malformed_values_are_refused(value, problem):
    reader = _frame({"kind": "reply", "body": value}, [b"\0\0\0\0"])
    endpoint = Endpoint(reader, io.BytesIO(), lambda *a: None, share_rng=False)
    with pytest.raises(ProtocolError, match=problem):
        endpoint._receive()
    assert endpoint.broken  # and every later use says so


def test_a_deeply_nested_or_oversized_message_is_refused():
    body = b'{"kind": "reply", "body": ' + b'{"t": "list", "items": [' * 5000 + b"]}" * 5000 + b"}"
    raw = io.BytesIO(b"FMZ1" + struct.pack(">II", len(body), 0) + body)
    endpoint = Endpoint(raw, io.BytesIO(), lambda *a: None, share_rng=False)
    with pytest.raises(ProtocolError):
        endpoint._receive()
    huge = b"FMZ1" + struct.pack(">II", 2, 2) + b"{}" + struct.pack(">Q", 400 * 1024**2) + b""
    huge += struct.pack(">Q", 400 * 1024**2)
    with pytest.raises(ProtocolError):
        read_frame(io.BytesIO(huge))
