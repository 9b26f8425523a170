"""The course's training recipes: which data, which network, how long to train.

The notebooks, the command line and the grader all train through these two
functions, with the blanks (``BCPolicy``, ``bc_loss``, ``FlowMatchingSchedule``,
``flow_matching_loss``) taken from a loaded notebook module.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import torch

from flappy.dagger import DaggerConfig
from flappy.demos import collect_demos
from flappy.policies import FlowMatchingPolicy, make_velocity_net
from flappy.training import TrainConfig, TrainResult, train

DEMO_EPISODES = 100  # fixed: BC's failure on hard is part of the lesson, and more data blurs it
DEMO_SEED = 0
# BC in 1000 steps: as many as BC needs to fly every easy course and every hard one of the upper-gap expert, over
# 3 seeds (benchmarks/RESULTS.md, "BC and DAgger's training budget"); on the hard course it crashes at any length.
BC_TRAIN = TrainConfig(steps=1000, batch_size=256, lr=1e-3, warmup_steps=0, final_lr_fraction=1.0)
# Flow matching in 600 steps: the network's preconditioning (flappy.unet) makes the chunks' part of the loss
# as large as the noise's, the pairs where the bird must pick a gap are drawn 8 times as often, and a short
# schedule learns fastest without a weight average. Measured in benchmarks/RESULTS.md ("Flow matching's
# training budget"): on the hard course 980 (955 to 992) over 3 seeds, and 271 with one Euler step.
FM_TRAIN = TrainConfig(steps=600, batch_size=256, lr=3e-3, warmup_steps=100, choice_weight=8)

# Problem 3: DAgger with the upper-gap expert as labeller, from a learner that saw very little. BC on the
# upper-gap expert's 100 demonstrations flies every hard course (P1), and so does BC on the first 1000 of its
# (state, chunk) pairs; on the first 250 (two pipes) it crashes, and DAgger starts there. Measured in
# benchmarks/RESULTS.md ("Problem 3").
DAGGER_RULE = "upper"
DAGGER_START_PAIRS = 250
# 1500 steps a training. With 500 the grader's loop still ends at 1000 over 3 seeds and the start alone still
# crashes, but the notebook's first DAgger learner flies only 613 and falls below BC on as many of the expert's
# pairs (benchmarks/RESULTS.md, "BC and DAgger's training budget"): the lesson's own figure needs the 1500.
DAGGER_TRAIN = TrainConfig(steps=1500, batch_size=256, lr=1e-3, warmup_steps=0, final_lr_fraction=1.0)
DAGGER = DaggerConfig(iterations=3, episodes_per_iteration=2, beta0=0.5, beta_decay=0.5, mode="hard", seed=0,
                      train=DAGGER_TRAIN)

# Problem 3's tilt setting (flappy.env_tilt), where a learner's errors compound: the same loop and learner, with
# the balancing expert. BC on its demonstrations tips over at any amount of them; DAgger starts from as many
# pairs as on the hard course. Measured in benchmarks/RESULTS.md ("Problem 3: the tilt setting").
TILT_DAGGER = replace(DAGGER, mode="tilt")
TILT_STATE_DIM = 6

# Every set of demonstrations the notebooks collect, as ``(mode, n_episodes, seed, rule)``
# (P1: easy and hard, the data study's 300 and 1000 episodes, the upper-gap expert; P2, P3 and the
# grader: hard and the upper-gap expert's; P3 and its grader: the tilt setting's balancing expert).
# ``flappy.demos.prepare_demos(LESSON_DEMOS)`` collects them ahead of time.
DATA_STUDY_EPISODES = (300, 1000)
LESSON_DEMOS = (
    ("easy", DEMO_EPISODES, DEMO_SEED, "random"),
    ("hard", DEMO_EPISODES, DEMO_SEED, "random"),
    *(("hard", n, DEMO_SEED, "random") for n in DATA_STUDY_EPISODES),
    ("hard", DEMO_EPISODES, DEMO_SEED, "upper"),
    ("tilt", DEMO_EPISODES, DEMO_SEED, "upper"),
)
# Those the cells before the studies at the end of each notebook collect (P1 and P2: easy and hard; P3 the
# upper-gap expert's and the balancing expert's too); the studies collect the rest.
BEFORE_THE_STUDIES_DEMOS = (*LESSON_DEMOS[:2], *LESSON_DEMOS[-2:])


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
        policy = dagger_learner(defs.BCPolicy, mode)()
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


def problem1_learner(folder=None, missing_ok: bool = True):
    """``(BCPolicy, bc_loss)`` of the Problem 1 notebook in ``folder`` (default: the working folder or below).

    Where that notebook cannot be found or loaded, both are stand-ins that raise a
    ``NameError`` saying why when used, so a Problem 3 notebook still runs to its end;
    with ``missing_ok=False`` a ``NotebookError`` says so at once (the command line).
    """
    from flappy.homework import P1_NOTEBOOK, find_notebook
    from flappy.notebook_loader import NotebookError, load_notebook

    try:
        defs = load_notebook(find_notebook(P1_NOTEBOOK, folder), strict=False)
        return defs.BCPolicy, defs.bc_loss
    except (FileNotFoundError, NotebookError, AttributeError) as error:
        why = f"Problem 1's BCPolicy and bc_loss could not be loaded ({error})"
        if not missing_ok:
            raise NotebookError(f"{why}: Problem 3's learner is Problem 1's; put your P1 notebook beside it") from None
        print(why)

        def unavailable(*args, **kwargs):
            raise NameError(why)

        return unavailable, unavailable


def start_of_dagger(progress: bool = True, setting: str = "hard"):
    """DAgger's first data: the first ``DAGGER_START_PAIRS`` pairs of the setting's expert (the upper-gap one on
    the hard course, the balancing one in the tilt setting), ``(n, 4), (n, 20)`` (``(n, 6)`` states in the tilt)."""
    from flappy.dagger import first_steps

    return first_steps(dagger_demos(setting, progress), DAGGER_START_PAIRS)


def dagger_demos(setting: str = "hard", progress: bool = True):
    """The ``DEMO_EPISODES`` demonstrations of Problem 3's expert in ``setting`` ('hard' or 'tilt')."""
    if setting not in ("hard", "tilt"):
        raise ValueError(f"Problem 3 runs DAgger on 'hard' or 'tilt', not {setting!r}")
    return collect_demos(setting, DEMO_EPISODES, DEMO_SEED, rule=DAGGER_RULE, progress=progress)


def dagger_learner(BCPolicy, setting: str = "hard"):
    """``make_policy()`` for DAgger (or BC) in ``setting``: a fresh ``BCPolicy`` that reads the setting's states."""
    if setting == "tilt":
        return functools.partial(BCPolicy, state_dim=TILT_STATE_DIM)
    return BCPolicy
