"""Train the graded flow-matching policy, optionally reusing an earlier identical training.

Training depends only on the student's ``interpolate`` and ``flow_matching_loss`` (and
the seed and budget), so a grader run over many variants that share them, such as the
bug catalogue, may set ``AUTOGRADER_TRAIN_CACHE`` to a folder and train each distinct
pair once. Real grading leaves it unset: every submission trains afresh.
"""

from __future__ import annotations

import hashlib
import marshal
import os
from pathlib import Path

import torch


def _code_key(defs, config, seed: int) -> str:
    digest = hashlib.sha256(repr((config, seed)).encode())
    for fn in (defs.FlowMatchingSchedule.interpolate, defs.flow_matching_loss):
        code = fn.__code__
        digest.update(marshal.dumps(code.replace(co_filename="", co_firstlineno=1)))
    from flappy.demos import _fingerprint

    digest.update(_fingerprint().encode())
    return digest.hexdigest()[:20]


def trained_flow_policy(defs, config, seed: int):
    """``(policy, TrainResult)`` for the student's definitions; see the module docstring."""
    from flappy import recipes
    from flappy.training import TrainResult

    folder = os.environ.get("AUTOGRADER_TRAIN_CACHE")
    path = Path(folder) / f"fm-{_code_key(defs, config, seed)}.pt" if folder else None
    if path is not None and path.exists():
        policy = recipes.make_flow_policy(defs, seed)
        saved = torch.load(path, weights_only=True)
        policy.model.load_state_dict(saved["model"])
        policy.eval()
        return policy, TrainResult(losses=saved["losses"], seconds=0.0)
    policy, run = recipes.train_flow(defs, "hard", seed, config=config, progress=False)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        torch.save({"model": policy.model.state_dict(), "losses": run.losses}, tmp)
        os.replace(tmp, path)
    return policy, run
