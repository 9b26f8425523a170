"""The course's training recipes: which data, which network, how long to train.

The notebooks, the command line and the grader all train through these two
functions, with the blanks (``BCPolicy``, ``bc_loss``, ``FlowMatchingSchedule``,
``flow_matching_loss``) taken from a loaded notebook module.
"""

from __future__ import annotations

from dataclasses import replace

import torch

from flappy.demos import collect_demos
from flappy.policies import FlowMatchingPolicy, make_velocity_net
from flappy.training import TrainConfig, TrainResult, train

DEMO_EPISODES = 100  # fixed: BC's failure on hard is part of the lesson, and more data blurs it
DEMO_SEED = 0
BC_TRAIN = TrainConfig(steps=4000, batch_size=256, lr=1e-3, warmup_steps=0, final_lr_fraction=1.0)
FM_TRAIN = TrainConfig(steps=2000, batch_size=256, lr=2e-3, warmup_steps=100, ema_decay=0.995)

# Every set of demonstrations the two notebooks collect, as ``(mode, n_episodes, seed, rule)``
# (P1: easy and hard, the data study's 300 and 1000 episodes, the upper-gap expert; P2 and the
# grader: hard). ``flappy.demos.prepare_demos(LESSON_DEMOS)`` collects them ahead of time.
DATA_STUDY_EPISODES = (300, 1000)
LESSON_DEMOS = (
    ("easy", DEMO_EPISODES, DEMO_SEED, "random"),
    ("hard", DEMO_EPISODES, DEMO_SEED, "random"),
    *(("hard", n, DEMO_SEED, "random") for n in DATA_STUDY_EPISODES),
    ("hard", DEMO_EPISODES, DEMO_SEED, "upper"),
)
# Those the cells before the studies at the end of each notebook collect; the studies collect the rest.
BEFORE_THE_STUDIES_DEMOS = LESSON_DEMOS[:2]


def _require(defs, *names: str) -> None:
    missing = [n for n in names if not hasattr(defs, n)]
    if missing:
        raise AttributeError(f"the notebook defines no {', '.join(missing)}: keep the names the blanks were given")


def train_bc(defs, mode: str = "hard", seed: int = 0, config: TrainConfig = BC_TRAIN, progress: bool = True,
             demos=None) -> tuple[torch.nn.Module, TrainResult]:
    """Train ``defs.BCPolicy`` with ``defs.bc_loss`` on the expert's demonstrations of ``mode``."""
    _require(defs, "BCPolicy", "bc_loss")
    demos = demos or collect_demos(mode, DEMO_EPISODES, DEMO_SEED, progress=progress)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        policy = defs.BCPolicy()
    result = train(policy, defs.bc_loss, demos.states, demos.actions, replace(config, seed=seed), progress=progress)
    return policy, result


def make_flow_policy(defs, seed: int = 0, num_steps: int = 20) -> FlowMatchingPolicy:
    """A fresh FlowMatchingPolicy: the kit's U-Net and the notebook's schedule."""
    _require(defs, "FlowMatchingSchedule")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = make_velocity_net()
    return FlowMatchingPolicy(defs.FlowMatchingSchedule(num_steps=num_steps), model)


def train_flow(defs, mode: str = "hard", seed: int = 0, config: TrainConfig = FM_TRAIN, progress: bool = True,
               demos=None) -> tuple[FlowMatchingPolicy, TrainResult]:
    """Train a flow-matching policy with ``defs.flow_matching_loss`` on the demonstrations of ``mode``."""
    _require(defs, "FlowMatchingSchedule", "flow_matching_loss")
    demos = demos or collect_demos(mode, DEMO_EPISODES, DEMO_SEED, progress=progress)
    policy = make_flow_policy(defs, seed)
    result = train(policy, defs.flow_matching_loss, demos.states, demos.actions, replace(config, seed=seed),
                   progress=progress)
    return policy, result


def bc_from_notebook(path, mode: str = "hard", seed: int = 0, progress: bool = True):
    """Train the BC policy of the P1 notebook at ``path``: ``(policy, None)`` or ``(None, why not)``."""
    from flappy.notebook_loader import NotebookError, load_notebook, unfilled_blank

    try:
        policy, _ = train_bc(load_notebook(path), mode, seed, progress=progress)
    except NotImplementedError as error:
        return None, f"Problem 1 is not finished: {unfilled_blank(error) or 'a blank'} still raises NotImplementedError."
    except NotebookError as error:
        return None, f"Problem 1's notebook could not be used: {error}"
    return policy, None
