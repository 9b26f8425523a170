"""What the grader measured in an end-to-end task, in a line for the student's feedback.

Without a re-run of the notebook (``RestartingExecute.rerun = "none"``), the feedback's
only fresh numbers are the grader's: this line says what the student's code did on the
grader's courses, how long its episodes lasted and where they ended.
"""

from __future__ import annotations

import numpy as np

from flappy.env import MAX_STEPS


def describe_episodes(result, policy: str) -> str:
    """One line: ``policy`` (what flew) on the grader's courses, episode lengths and crash places."""
    lengths = np.asarray(result.lengths)
    ended = result.endings()
    crashed = len(lengths) - ended["survived"]
    line = (f"measured by the grader: {policy} flew {len(lengths)} episodes of the {result.mode} course "
            f"(seed {result.seed}), {result.mean:.1f} ± {result.std:.1f} steps (min {lengths.min():.0f}, median "
            f"{np.median(lengths):.0f}, max {lengths.max():.0f}); {ended['survived']} reached the "
            f"{MAX_STEPS}-step limit")
    if not crashed:
        return line + ", none crashed"
    places = [f"{ended[key]} {label}" for key, label in (
        ("single", "at a single pipe"), ("double: divider", "on a double pipe's divider"),
        ("double: other", "elsewhere at a double pipe"), ("none", "with no pipe ahead")) if ended[key]]
    return line + f"; {crashed} crashed: " + ", ".join(places)
