"""Train the graded flow-matching policy, optionally reusing an earlier identical training.

Training depends only on the student's ``interpolate`` and ``flow_matching_loss`` (and
the seed and budget). A grader run over many variants, such as the bug catalogue, may
set ``AUTOGRADER_TRAIN_CACHE`` to a folder: variants whose two functions give the same
numbers on a fixed probe (same random draws, same values to 1e-4) share one training.
Real grading leaves it unset, and every submission trains afresh.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from flappy.files import atomic_open


def _behaviour_key(defs, config, seed: int) -> str:
    """Hash of what interpolate and the loss compute on a fixed probe, the budget and the kit's code."""
    from flappy.demos import _fingerprint
    from flappy.files import source_digest
    from flappy.policies import FlowMatchingPolicy, make_velocity_net

    # The network and the training code too: a cache kept across a change of either must miss.
    digest = source_digest("unet.py", "policies.py", "training.py", "recipes.py",
                           salt=repr((config, seed, _fingerprint())))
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
    """``(actor, TrainResult)`` for the student's definitions in ``worker``; see the module docstring.

    The training runs in the sandboxed worker; the cache lives here, holding weights
    (tensors) that the harness received as data and hands back as data.
    """
    from autograder.harness import trained_policy
    from flappy.training import TrainResult

    folder = os.environ.get("AUTOGRADER_TRAIN_CACHE")
    path = Path(folder) / f"fm-{_behaviour_key(worker.defs, config, seed)}.pt" if folder else None
    if path is not None and path.exists():
        saved = torch.load(path, weights_only=True)
        return worker.flow_policy(seed, saved["model"]), TrainResult(losses=saved["losses"], seconds=0.0)
    actor, run, weights = trained_policy(worker, "flow", "hard", seed, config, keep_weights=path is not None)
    if path is not None:
        with atomic_open(path, "wb") as handle:
            torch.save({"model": weights, "losses": run.losses}, handle)
    return actor, run
