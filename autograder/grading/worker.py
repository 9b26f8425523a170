"""The sandboxed worker: the one process where a student's code runs while it is graded.

Started by :mod:`autograder.grading.worker_client` inside :mod:`autograder.grading.sandbox` (or forked
there, ready, by the notebook's zygote: :mod:`autograder.grading.zygote`), it reads
requests on its stdin and answers on its stdout in the wire format of
:mod:`autograder.grading.protocol`, and does what the harness asks: load the notebook's
answer cells (sent as text), hand out its definitions as numbered objects, get their
attributes, call them (the harness's probe networks and schedules are called back
over the same pipe, gradients included), list a module's linear layers, and train a
policy with the student's blanks on demonstrations the harness sends.

Nothing it answers is believed: the harness scores only what it computes from the
values it gets, as it would score the student's own functions' return values. So
the worker needs no secret and holds none; it sees the student library (``flappy``),
these two modules and its scratch folder. It also builds the student library's own
objects from data (an expert, a DAgger configuration, a learner's visited states) for
checks that hand them to the student's code.

Its standard streams are taken for the protocol before any student code runs; the
student's prints go nowhere (file descriptors 0, 1 and 2 point at ``/dev/null``).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

if __name__ == "__main__":  # run as a file in the sandbox: the kit's folder holds only what the worker may see
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def _take_the_streams():
    """The protocol's reader and writer; then stdin, stdout and stderr become /dev/null."""
    reader = os.fdopen(os.dup(0), "rb")
    writer = os.fdopen(os.dup(1), "wb")
    quiet = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):
        os.dup2(quiet, fd)
    return reader, writer


class Actor:
    """A trained policy as ``actor(states (B, 4) float32) -> (B, 20) float32``, for the harness's episodes."""

    def __init__(self, policy):
        from flappy.rollout import chunk_function

        self._act = chunk_function(policy)

    def __call__(self, states):
        import numpy as np

        return self._act(np.asarray(states, dtype=np.float32), None)


class Worker:
    """What the harness may ask of the student's side."""

    def __init__(self, scratch: Path):
        self.scratch = scratch
        self.definitions = None

    def serve(self, op: str, body: dict, codec):
        if op == "load":
            return self._load(body)
        if op == "getattr":
            return getattr(body["obj"], _name(body.get("name")))
        if op == "call":
            target, args, kwargs = body["obj"], body.get("args", []), body.get("kwargs", {})
            return self.endpoint.run_recorded(body, codec, lambda: target(*args, **kwargs))
        if op == "linear_layers":
            from torch import nn

            return [[m.in_features, m.out_features] for m in body["obj"].modules() if isinstance(m, nn.Linear)]
        if op == "train":
            return self._train(body)
        if op == "flow_policy":
            return self._flow_policy(body)
        if op == "library":
            from flappy.dagger import library_object

            return library_object(_name(body.get("name")), **(body.get("kwargs") or {}))
        raise ValueError(f"the worker does not know {op!r}")

    def _load(self, body: dict):
        from flappy.notebook_loader import notebook_module, parse_notebook

        name = Path(_name(body.get("name"))).name
        cells = body.get("course_cells") or {}
        if not isinstance(cells, dict) or not all(
                isinstance(names, list) and all(isinstance(n, str) for n in names) for names in cells.values()):
            raise ValueError("the course's answer cells came in the wrong form")
        # Named as the student's file, so that every message about it names that file.
        notebook = parse_notebook(body["text"], name)
        # As the kernel runs them: a cell that fails costs only the tasks that need its names.
        self.definitions = notebook_module(notebook, Path(name), strict=False, course_cells=cells)
        return self.definitions

    def _train(self, body: dict) -> dict:
        from flappy import recipes
        from flappy.demos import Demos
        from flappy.training import TrainConfig

        config = TrainConfig(**body["config"])
        demos = Demos(body["states"], body["actions"], body["episode"], body["mode"], body["demo_seed"])
        train = {"bc": recipes.train_bc, "flow": recipes.train_flow}[body["recipe"]]
        policy, run = train(self.definitions, body["mode"], body["seed"], config, progress=False, demos=demos)
        weights = None
        if body.get("weights"):
            weights = {k: v.detach().clone() for k, v in policy.model.state_dict().items()}
        return {"actor": Actor(policy), "losses": [float(x) for x in run.losses], "weights": weights}

    def _flow_policy(self, body: dict) -> Actor:
        from flappy import recipes

        policy = recipes.make_flow_policy(self.definitions, body["seed"])
        policy.model.load_state_dict(body["weights"])
        policy.eval()
        return Actor(policy)


def _name(value) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError("a name must be a non-empty string")
    return value


def _prepare(threads: int) -> None:
    """What every task's worker needs before the first request, done before any student code runs."""
    import torch

    torch.set_num_threads(threads)
    # What a first check would otherwise wait for (autograd's engine, the loader), done now. Not the
    # meta device's first operation: it costs 1.5 to 2 s of CPU, and only two of P2's checks use it.
    probe = torch.zeros(1, requires_grad=True)
    (probe * 2).sum().backward()
    import autograder.grading.protocol  # noqa: F401
    import flappy.notebook_loader  # noqa: F401


def _serve_the_harness(reader, writer) -> int:
    """Answer the harness on the protocol's streams until it closes the pipe: grading is over."""
    from autograder.grading.protocol import Endpoint

    worker = Worker(Path.cwd())
    endpoint = Endpoint(reader, writer, worker.serve, student_side=True)
    worker.endpoint = endpoint
    return endpoint.serve_forever()


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="autograder.grading.worker")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--zygote", type=int, metavar="FD",
                        help="serve as the zygote of a notebook's workers, on the listening socket FD")
    parser.add_argument("--backstop", type=int, help="the zygote's own end, in seconds from its start (its wall limit and "
                        "the sandbox's backstop, set by autograder.grading.workers)")
    args = parser.parse_args(argv)
    if args.zygote is not None:
        if args.backstop is None:
            parser.error("a zygote needs --backstop")
        from autograder.grading.zygote import serve_as_zygote

        return serve_as_zygote(args.zygote, args.backstop, lambda: _prepare(args.threads),
                               lambda: _serve_the_harness(*_take_the_streams()))
    streams = _take_the_streams()  # first: nothing printed from here on reaches the harness's pipe
    # Chosen (and cached) now, while the scratch folder is empty: torch asks for it lazily,
    # and a student's disk filler must not make the student's own correct code fail.
    tempfile.gettempdir()
    _prepare(args.threads)
    return _serve_the_harness(*streams)


if __name__ == "__main__":
    raise SystemExit(main())
