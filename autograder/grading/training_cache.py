"""The end-to-end tasks' trainings and episodes, and the checks' reports, reused across a run of many gradings.

A grader run over many hand-ins of known code, such as the kit's tests and the bug
catalogue, may set ``AUTOGRADER_TRAIN_CACHE`` to a folder. Then each distinct piece of
work is done once per folder, and every later grading that needs it reads it back:

* an **outcome** (the training's losses and the evaluation's episodes) is keyed by the
  exact text of the notebook's answer cells, the task, its budget and seed, and the
  grader's code: the same code, graded again, gives the same numbers (one torch
  thread, fixed seeds), so reading them back changes no grade;
* a **flow-matching training** is also keyed by what the student's ``interpolate`` and
  ``flow_matching_loss`` compute on a fixed probe (same random draws, same values to
  1e-4), so variants of other styles that train alike share one training;
* the **episodes** of such a shared training are keyed by that training, the
  evaluation, and the first query of the episodes: the chunks the student's own
  ``sample`` returns for all their start states, bit for bit. A ``sample`` that
  computes anything else (another noise, another step, another RNG state left by
  the notebook) answers differently and flies its own episodes;
* a **report** of a task's checks, where ``AUTOGRADER_REPORT_CACHE`` names a folder too,
  is keyed like an outcome by the answer cells' text, the notebook's name, the whole
  task (checks, points, limits) and the grader's code. Only a report whose checks all
  ran to their end is kept: one that met a limit of time or memory depends on the
  machine's load, not only on the code. The tests that watch what a hand-in's code does
  while it is checked (the red team, the sandboxes, Gradescope's zip) leave it unset.

Two graders that need the same entry at once wait for each other (a lock file beside
it) instead of doing the work twice. Real grading leaves the variables unset, and
every submission is checked, trained and flown afresh.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from contextlib import contextmanager
from pathlib import Path

from flappy.files import atomic_open, files_digest

CACHE_VARIABLE = "AUTOGRADER_TRAIN_CACHE"
REPORT_CACHE_VARIABLE = "AUTOGRADER_REPORT_CACHE"
_KIT = Path(__file__).resolve().parents[2]
# The code an outcome depends on besides the student's: the library, the checks and the grader's side.
_OUTCOME_CODE = ("flappy/*.py", "autograder/grading/checks/*.py", "autograder/grading/worker_client.py",
                 "autograder/grading/workers.py", "autograder/grading/separate_user.py", "autograder/grading/worker.py",
                 "autograder/grading/course_cells.py",
                 "autograder/grading/protocol.py", "autograder/course/thresholds.py", "autograder/grading/training_cache.py")


def _folder() -> Path | None:
    folder = os.environ.get(CACHE_VARIABLE)
    return Path(folder) if folder else None


@contextmanager
def _locked(path: Path):
    """Hold an exclusive lock on ``path``'s lock file (released when the process dies, too)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _kit_digest() -> str:
    return files_digest(_KIT, _OUTCOME_CODE)


def outcome_key(notebook_text: str, task: str, config, seed: int) -> str:
    """Key of an end-to-end outcome: the answer cells' text, the task, its budget and seed, the grader's code."""
    from flappy.demos import code_fingerprint
    from flappy.notebook_loader import answer_cells

    cells = answer_cells(json.loads(notebook_text))
    salt = json.dumps([cells, task, repr(config), seed, code_fingerprint(), _kit_digest()])
    return hashlib.sha256(salt.encode()).hexdigest()[:24]


def _saved_result(result) -> dict:
    import numpy as np

    return {"mode": result.mode, "seed": result.seed, "lengths": np.asarray(result.lengths).tolist(),
            "crashes": list(result.crashes), "crash_pipe_kinds": list(result.crash_pipe_kinds),
            "pipes_passed": None if result.pipes_passed is None else np.asarray(result.pipes_passed).tolist(),
            # Of the paths, the worst episode's: the one the feedback's figure draws.
            "worst_path": None if result.paths is None else
            [int(np.argmin(result.lengths)), np.asarray(result.paths[int(np.argmin(result.lengths))]).tolist()]}


def _read_result(saved: dict):
    import numpy as np

    from flappy.rollout import EvalResult

    paths = None
    if saved.get("worst_path") is not None:
        worst, path = saved["worst_path"]
        paths = [None] * len(saved["lengths"])
        paths[worst] = np.asarray(path, dtype=np.float32)
    return EvalResult(saved["mode"], saved["seed"], np.asarray(saved["lengths"]), saved["crashes"],
                      None if saved["pipes_passed"] is None else np.asarray(saved["pipes_passed"]),
                      saved["crash_pipe_kinds"], paths)


def episodes_once(notebook: Path, task: str, config, seed: int, fly):
    """``(EvalResult, losses)`` of ``fly() -> (EvalResult, TrainResult)``, read back where this code already flew.

    ``notebook``: the hand-in being graded; without ``AUTOGRADER_TRAIN_CACHE`` this is ``fly()``.
    """
    folder = _folder()
    if folder is None:
        result, run = fly()
        return result, run.losses
    path = folder / f"outcome-{task}-{outcome_key(Path(notebook).read_text(encoding='utf-8'), task, config, seed)}.json"
    with _locked(path):
        if path.exists():
            saved = json.loads(path.read_text())
            return _read_result(saved), saved["losses"]
        result, run = fly()
        saved = {**_saved_result(result), "losses": [float(loss) for loss in run.losses]}
        with atomic_open(path, "w") as handle:
            json.dump(saved, handle)
        return result, saved["losses"]


class _FlownBefore(Exception):
    """Raised from the first query of episodes that were flown before, to stop them and read them back."""

    def __init__(self, result):
        super().__init__("these episodes were flown before")
        self.result = result


def flights_once(actor, training: str | None, evaluation: str, fly):
    """``fly(actor) -> EvalResult``, read back where an actor of the same training answered the first query alike.

    ``training``: the key :func:`trained_flow_policy` gave (``None`` without the cache:
    then this is ``fly(actor)``); ``evaluation`` names the episodes (course, number,
    seed). The first query is the real one, with the worker's random state as the
    episodes find it, so reading back changes nothing that flying would have given.
    """
    import numpy as np

    folder = _folder()
    if folder is None or training is None:
        return fly(actor)
    seen = {}

    def first_answer_checked(states):
        chunks = actor(states)
        if not seen:
            seen["path"] = None  # an answer that is not an array of floats is left to the episodes to refuse
            if isinstance(states, np.ndarray) and isinstance(chunks, np.ndarray) and chunks.dtype.kind == "f":
                digest = hashlib.sha256(json.dumps([training, evaluation, _kit_digest()]).encode())
                for array in (states, chunks):
                    array = np.ascontiguousarray(array)
                    digest.update(repr((array.dtype.str, array.shape)).encode() + array.tobytes())
                seen["path"] = path = folder / f"flights-{digest.hexdigest()[:24]}.json"
                if path.exists():
                    raise _FlownBefore(_read_result(json.loads(path.read_text())))
        return chunks

    try:
        result = fly(first_answer_checked)
    except _FlownBefore as flown:
        return flown.result
    if seen.get("path"):  # two graders flying the same episodes at once both write the same file, atomically
        with atomic_open(seen["path"], "w") as handle:
            json.dump(_saved_result(result), handle)
    return result


def flow_behaviour_key(defs, config, seed: int) -> str:
    """Hash of what interpolate and the loss compute on a fixed probe, the budget and the kit's code."""
    import torch

    from flappy.demos import code_fingerprint
    from flappy.files import source_digest
    from flappy.policies import FlowMatchingPolicy, make_velocity_net

    # The network and the training code too: a cache kept across a change of either must miss.
    digest = source_digest("unet.py", "policies.py", "training.py", "recipes.py",
                           salt=repr((config, seed, code_fingerprint())))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(1234)
        x1, t = torch.rand(64, 20), torch.rand(64)
        schedule = defs.FlowMatchingSchedule()
        # Twice on one schedule: a schedule that keeps its first noise trains differently.
        first = schedule.interpolate(x1, t)
        second = schedule.interpolate(x1, t)
        policy = FlowMatchingPolicy(defs.FlowMatchingSchedule(), make_velocity_net())
        loss = defs.flow_matching_loss(policy, torch.rand(64, 4), x1)
    for value in (*first, *second, loss):
        digest.update(torch.round(value.detach().double() * 1e4).to(torch.int64).numpy().tobytes())
    return digest.hexdigest()[:20]


def trained_flow_policy(worker, config, seed: int):
    """``(actor, TrainResult, key)`` for the student's definitions in ``worker``; see the module docstring.

    The training runs in the sandboxed worker; the cache lives here, holding weights
    (tensors) that the harness received as data and hands back as data. ``key`` names
    the training for :func:`flights_once` (``None`` without the cache).
    """
    import torch

    from autograder.grading.worker_client import trained_policy
    from flappy.training import TrainResult

    folder = _folder()
    if folder is None:
        actor, run, _ = trained_policy(worker, "flow", "hard", seed, config)
        return actor, run, None
    key = flow_behaviour_key(worker.defs, config, seed)
    path = folder / f"fm-{key}.pt"
    with _locked(path):
        if path.exists():
            saved = torch.load(path, weights_only=True)
            return worker.flow_policy(seed, saved["model"]), TrainResult(losses=saved["losses"], seconds=0.0), key
        actor, run, weights = trained_policy(worker, "flow", "hard", seed, config, keep_weights=True)
        with atomic_open(path, "wb") as handle:
            torch.save({"model": weights, "losses": run.losses}, handle)
        return actor, run, key


# How a check's message reads when the worker met a limit or died (autograder.grading.worker_client, _why_it_ended,
# and autograder.grading.grade): such a report says how loaded the machine was, and is never kept.
_NOT_KEPT = ("did not finish within", "used more than", "was killed", "ended early", "stopped talking",
             "could not run your code", "took the grader more than")


def report_key(notebook_text: str, name: str, task) -> str:
    """Key of a task's report: the answer cells' text, the notebook's name, the task, the grader's code."""
    from autograder.grading import sandbox
    from flappy.demos import code_fingerprint
    from flappy.notebook_loader import answer_cells

    cells = answer_cells(json.loads(notebook_text))
    salt = json.dumps([cells, name, repr(task), code_fingerprint(), _kit_digest(), sandbox.unsandboxed()])
    return hashlib.sha256(salt.encode()).hexdigest()[:24]


def report_once(notebook: Path, task, check):
    """The checks' report ``check() -> list | None`` of ``task`` on ``notebook``, read back where it was kept.

    Without ``AUTOGRADER_REPORT_CACHE`` this is ``check()``. ``None`` (the harness left
    no report) and a report with a check that met a limit are never kept.
    """
    folder = os.environ.get(REPORT_CACHE_VARIABLE)
    if not folder:
        return check()
    key = report_key(Path(notebook).read_text(encoding="utf-8"), Path(notebook).name, task)
    path = Path(folder) / f"report-{task.grade_id}-{key}.json"
    with _locked(path):
        if path.exists():
            return json.loads(path.read_text())
        checks = check()
        if checks is not None and not any(phrase in (c.get("message") or "") for c in checks for phrase in _NOT_KEPT):
            with atomic_open(path, "w") as handle:
                json.dump(checks, handle)
        return checks
