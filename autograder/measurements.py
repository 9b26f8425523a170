"""What the grader measured in an end-to-end task, in a line for the student's feedback.

Without a re-run of the notebook (``RestartingExecute.rerun = "none"``), the feedback's
only fresh numbers are the grader's: this line says what the student's code did on the
grader's courses, how long its episodes lasted and where they ended.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from flappy.env import MAX_STEPS


def where_episodes_ended(result) -> Counter:
    """Episodes of an :class:`~flappy.rollout.EvalResult` by how they ended.

    Keys: ``"survived"``, ``"single pipe"``, ``"double pipe: divider"``, ``"double pipe: other"``
    and ``"no pipe ahead"`` (a crash into the floor or ceiling between pipes).
    """
    kinds = list(result.crash_pipe_kinds) or [None] * len(result.crashes)
    counts = Counter()
    for crash, kind in zip(result.crashes, kinds):
        if crash is None:
            counts["survived"] += 1
        elif kind == "single":
            counts["single pipe"] += 1
        elif kind == "double":
            counts["double pipe: divider" if crash == "divider" else "double pipe: other"] += 1
        else:
            counts["no pipe ahead"] += 1
    return counts


def describe_episodes(result, policy: str) -> str:
    """One line: ``policy`` (what flew) on the grader's courses, episode lengths and crash places."""
    lengths = np.asarray(result.lengths)
    ended = where_episodes_ended(result)
    crashed = len(lengths) - ended["survived"]
    line = (f"measured by the grader: {policy} flew {len(lengths)} episodes of the {result.mode} course "
            f"(seed {result.seed}), {result.mean:.1f} ± {result.std:.1f} steps (min {lengths.min():.0f}, median "
            f"{np.median(lengths):.0f}, max {lengths.max():.0f}); {ended['survived']} reached the "
            f"{MAX_STEPS}-step limit")
    if not crashed:
        return line + ", none crashed"
    places = [f"{ended[key]} at a single pipe" if key == "single pipe" else f"{ended[key]} {label}"
              for key, label in (("single pipe", ""), ("double pipe: divider", "on a double pipe's divider"),
                                 ("double pipe: other", "elsewhere at a double pipe"),
                                 ("no pipe ahead", "with no pipe ahead")) if ended[key]]
    return line + f"; {crashed} crashed: " + ", ".join(places)
