"""Figures that more than one notebook draws: the courses, loss curves, the double pipe, crash causes.

Every function of the figure modules (this one, :mod:`flappy.figures_bc`, :mod:`flappy.figures_flow`
and :mod:`flappy.figures_dagger`, one per problem) draws into a new matplotlib figure and returns
it, so a notebook cell shows it once and a script can save it. Titles that state a finding (BC
aims at the divider, one Euler step lands on the mean) are computed from the data drawn, so a
figure of other results never claims what it does not show.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from flappy.drawing import pyplot as _plt
from flappy.env import FlappyEnv
from flappy.layout import DIVIDER_HALF_HEIGHT, DOUBLE_GAP_HEIGHT, DOUBLE_GAP_OFFSET

EXPERT_COLOUR, BC_COLOUR, FLOW_COLOUR = "tab:orange", "black", "tab:purple"


def show_courses(seed: int = 0, steps: int = 150):
    """Frames of an easy and a hard course, ``steps`` steps in (the expert flying)."""
    from flappy.expert import Expert

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3))
    for ax, mode in zip(axes, ("easy", "hard")):
        env = FlappyEnv(mode)
        env.reset(seed=seed)
        expert = Expert(seed)
        for _ in range(steps):
            env.step(expert.plan(env)[0])
        ax.imshow(env.render_frame(plan=expert.plan(env)), interpolation="nearest")
        obs = env._observation()
        ax.set_title(f"{mode}: obs = [" + ", ".join(f"{v:.2f}" for v in obs) + "]", fontsize=9)
        ax.set_axis_off()
    fig.suptitle("The bird (yellow) and the expert's planned chunk (magenta dots)", fontsize=10)
    fig.tight_layout()
    return fig



def plot_losses(*results, labels=(), title: str = "training loss", log: bool = True):
    """Loss curves of one or more :class:`~flappy.training.TrainResult` (raw and smoothed)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3))
    for i, result in enumerate(results):
        label = labels[i] if i < len(labels) else None
        line, = ax.plot(result.smoothed(), label=label)
        ax.plot(result.losses, color=line.get_color(), alpha=0.2, linewidth=0.5)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    if labels:
        ax.legend()
    fig.tight_layout()
    return fig



def approaching_double_pipe(demos, near: float | None = None, far: float | None = None) -> np.ndarray:
    """Indices of demo states at a double pipe whose distance lies in [near, far].

    The default window is the last 0.06 units before the expert commits to a gap.
    """
    from flappy.expert import DOUBLE_COMMIT_DISTANCE

    far = DOUBLE_COMMIT_DISTANCE + 0.005 if far is None else far
    near = far - 0.06 if near is None else near
    s = demos.states
    return np.flatnonzero((s[:, 1] != s[:, 2]) & (s[:, 0] >= near) & (s[:, 0] <= far))



def shade_double_pipe(ax, length: int):
    ax.axhspan(-DIVIDER_HALF_HEIGHT, DIVIDER_HALF_HEIGHT, color="tab:green", alpha=0.35, label="divider")
    for sign in (1, -1):
        centre = sign * DOUBLE_GAP_OFFSET
        ax.axhspan(centre - DOUBLE_GAP_HEIGHT / 2, centre + DOUBLE_GAP_HEIGHT / 2, color="tab:blue", alpha=0.15, label="gaps" if sign > 0 else None)
    ax.set_xlim(0, length - 1)
    ticks = sorted({0, *range(4, length, 5), length - 1})
    ax.set_xticks(ticks, [str(i + 1) for i in ticks])  # steps counted from 1
    ax.set_xlabel("step of the chunk")
    ax.set_ylabel("height relative to the divider's middle")



def at_divider(relative) -> np.ndarray:
    """Which heights (relative to a double pipe's midpoint) lie in front of the divider."""
    return np.abs(np.asarray(relative)) < DIVIDER_HALF_HEIGHT



CRASH_CAUSES = ("survived", "divider", "pipe", "floor", "ceiling")



def plot_crash_causes(results: dict, by_pipe: bool = False):
    """Bar chart of how episodes ended, one group per named :class:`~flappy.rollout.EvalResult`.

    ``by_pipe=True`` draws :func:`plot_crash_causes_by_pipe` instead (crashes at single vs
    double pipes).
    """
    if by_pipe:
        return plot_crash_causes_by_pipe(results)
    plt = _plt()
    causes = list(CRASH_CAUSES)
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    width = 0.8 / max(len(results), 1)
    for i, (name, result) in enumerate(results.items()):
        counts = Counter("survived" if c is None else c for c in result.crashes)
        bars = ax.bar(np.arange(len(causes)) + i * width, [counts.get(c, 0) for c in causes], width, label=name)
        ax.bar_label(bars, labels=[str(counts.get(c, 0) or "") for c in causes], fontsize=7, padding=1)
    ax.set_xticks(np.arange(len(causes)) + width * (len(results) - 1) / 2, causes)
    ax.set_ylabel("episodes")
    ax.set_title("How the episodes ended")
    ax.legend(fontsize=8)
    ax.margins(y=0.12)
    fig.tight_layout()
    return fig



def crash_counts_by_pipe(result) -> dict:
    """Episodes of ``result`` by ending: ``{'survived', 'single', 'double: divider', 'double: other'}`` -> count."""
    endings = result.endings()
    return {"survived": endings["survived"], "single": endings["single"] + endings["none"],
            "double: divider": endings["double: divider"], "double: other": endings["double: other"]}



def plot_crash_causes_by_pipe(results: dict):
    """Grouped bars: for each named :class:`~flappy.rollout.EvalResult`, episodes that survived, crashed
    with a single pipe ahead, and crashed with a double pipe ahead (the divider's share drawn solid)."""
    plt = _plt()
    names = list(results)
    counts = [crash_counts_by_pipe(results[name]) for name in names]
    fig, ax = plt.subplots(figsize=(max(2.2 * len(names) + 1.5, 7.5), 4.6))
    x = np.arange(len(names))
    width = 0.26
    survived = ax.bar(x - width, [c["survived"] for c in counts], width, color="0.7", label="survived")
    single = ax.bar(x, [c["single"] for c in counts], width, color="tab:blue", label="crashed at a single pipe")
    divider = [c["double: divider"] for c in counts]
    other = [c["double: other"] for c in counts]
    ax.bar(x + width, divider, width, color="tab:red", label="crashed at a double pipe: divider")
    double = ax.bar(x + width, other, width, bottom=divider, color="tab:red", alpha=0.4, hatch="//",
                    label="crashed at a double pipe: gap edge, floor, ...")
    for bars, values in ((survived, [c["survived"] for c in counts]), (single, [c["single"] for c in counts]),
                         (double, [d + o for d, o in zip(divider, other)])):
        ax.bar_label(bars, labels=[str(v) for v in values], fontsize=8, padding=1)
    ax.set_xticks(x, names, fontsize=9)
    ax.set_ylabel("episodes")
    ax.margins(y=0.15)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, frameon=False)
    crashed = [(sum(c.values()) - c["survived"], c, name) for c, name in zip(counts, names)]
    worst = max(crashed, key=lambda item: item[0])
    if worst[0]:
        n, c, name = worst
        at_double = c["double: divider"] + c["double: other"]
        ax.set_title(f"Where the episodes ended, by the pipe ahead at the crash\n{name}: {n} crashes, "
                     f"{at_double} at double pipes ({c['double: divider']} on the divider), "
                     f"{c['single']} at single pipes", fontsize=10)
    else:
        ax.set_title("Where the episodes ended: no crashes", fontsize=10)
    fig.tight_layout()
    return fig
