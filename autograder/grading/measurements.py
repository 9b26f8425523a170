"""What the grader measured in an end-to-end task, in a line and a figure for the student's feedback.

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
    course = "tilt setting's hard course" if result.mode == "tilt" else f"{result.mode} course"
    line = (f"measured by the grader: {policy} flew {len(lengths)} episodes of the {course} "
            f"(seed {result.seed}), {result.mean:.1f} ± {result.std:.1f} steps (min {lengths.min():.0f}, median "
            f"{np.median(lengths):.0f}, max {lengths.max():.0f}); {ended['survived']} reached the "
            f"{MAX_STEPS}-step limit")
    if not crashed:
        return line + ", none crashed"
    places = [f"{ended[key]} {label}" for key, label in (
        ("single", "at a single pipe"), ("double: divider", "on a double pipe's divider"),
        ("double: other", "elsewhere at a double pipe"), ("none", "with no pipe ahead"),
        ("tipped over", "tipped over")) if ended[key]]
    return line + f"; {crashed} crashed: " + ", ".join(places)


# The figure beside that line: what it shows of each ending, in the words of describe_episodes.
ENDINGS = {"survived": ("reached the step limit", "tab:green"), "single": ("crashed at a single pipe", "tab:red"),
           "double: divider": ("crashed on a double pipe's divider", "tab:purple"),
           "double: other": ("crashed elsewhere at a double pipe", "tab:orange"),
           "none": ("crashed with no pipe ahead", "tab:gray"),
           "tipped over": ("tipped over (the tilt setting)", "tab:brown")}
PATH_EVERY = 2  # steps between the points of a path kept for the figure (it is drawn a few hundred pixels wide)


def _rounded(path) -> list:
    return np.round(np.asarray(path, dtype=float)[::PATH_EVERY], 3).tolist()


def flight_figure(result, pass_mark: float, policy: str, expert=None) -> dict:
    """The data of the grader's figure of ``result`` (an EvalResult with paths): all of it measured here.

    Each episode's length and ending, the pass mark, and on the worst course (the
    shortest episode) the path ``policy`` flew, ``expert``'s (default: the course's
    expert, ``Expert()``) on the same course and the pipes there. JSON-ready.
    """
    from flappy.expert import Expert
    from flappy.rollout import record_rollout

    lengths = np.asarray(result.lengths)
    endings = result.episode_endings()
    worst = int(np.argmin(lengths))
    # The expert alone on that course: the same episode of the same evaluation seed.
    shown = record_rollout(expert or Expert(), result.mode, result.seed, worst, render=False)
    flown = result.paths[worst] if result.paths is not None and result.paths[worst] is not None else None
    far = float(np.max(np.asarray(flown)[:, 0])) if flown is not None else float(shown.path[-1][0])
    return {"policy": policy, "mode": result.mode, "seed": int(result.seed), "pass_mark": float(pass_mark),
            "lengths": lengths.astype(int).tolist(), "endings": endings,
            "worst": {"episode": worst, "length": int(lengths[worst]), "ending": endings[worst],
                      "flown": None if flown is None else _rounded(flown),
                      "expert": _rounded([p for p in shown.path if p[0] <= far + 0.6]),
                      "pipes": [[float(p.left), [float(g) for g in p.gaps]] for p in shown.layout.pipes
                                if p.left <= far + 0.6]}}


def _draw_lengths(ax, data: dict) -> None:
    lengths, endings = data["lengths"], data["endings"]
    ax.bar(range(len(lengths)), lengths, width=0.85, color=[ENDINGS[e][1] for e in endings])
    mean = float(np.mean(lengths))
    ax.axhline(data["pass_mark"], color="black", linestyle="--", linewidth=1.2,
               label=f"pass mark: a mean of {data['pass_mark']:g}")
    ax.axhline(mean, color="tab:blue", linewidth=1.5, label=f"your mean: {mean:.0f}")
    from matplotlib.patches import Patch

    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(color=colour, label=f"{endings.count(ending)} {label}")
                for ending, (label, colour) in ENDINGS.items() if endings.count(ending)]
    ax.set(xlabel=f"grading course ({data['mode']}, seed {data['seed']})", ylabel="steps flown",
           ylim=(0, MAX_STEPS * 1.32), xlim=(-1, len(lengths)))
    ax.legend(handles=handles, loc="upper center", ncol=2, fontsize=7, frameon=False)


def _draw_worst_course(ax, data: dict) -> None:
    from flappy.layout import DOUBLE_GAP_HEIGHT, PIPE_WIDTH, SINGLE_GAP_HEIGHT

    worst = data["worst"]
    for left, gaps in worst["pipes"]:
        half = (DOUBLE_GAP_HEIGHT if len(gaps) == 2 else SINGLE_GAP_HEIGHT) / 2
        edges = [0.0] + [y for g in sorted(gaps) for y in (g - half, g + half)] + [1.0]
        for bottom, top in zip(edges[::2], edges[1::2]):
            ax.add_patch(_rectangle((left, bottom), PIPE_WIDTH, top - bottom))
    expert = np.asarray(worst["expert"])
    ax.plot(expert[:, 0], expert[:, 1], color="tab:orange", linewidth=1.5, label="the expert")
    if worst["flown"]:
        flown = np.asarray(worst["flown"])
        ax.plot(flown[:, 0], flown[:, 1], color="tab:blue", linewidth=1.5, label="your policy")
        if worst["ending"] != "survived":
            ax.plot(flown[-1, 0], flown[-1, 1], "x", color="tab:red", markersize=9, markeredgewidth=2)
    ax.set(xlim=(0, max(expert[-1, 0], 1.0)), ylim=(0, 1), xlabel="course position", ylabel="height")
    ax.set_title(f"your worst course (episode {worst['episode']}): {worst['length']} steps, "
                 f"{ENDINGS[worst['ending']][0]}", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)


def _rectangle(corner, width, height):
    from matplotlib.patches import Rectangle

    return Rectangle(corner, width, height, color="tab:green", alpha=0.55, linewidth=0)


def figure_base64(figures: list[dict], why: str = "") -> str:
    """The first of a task's figures (or, where it has none, the card saying ``why``) as base64 PNG text."""
    import base64

    return base64.b64encode(figure_png(figures[0] if figures else None, why)).decode("ascii")


def figure_png(data: dict | None, why: str = "") -> bytes:
    """The figure as PNG bytes: ``data`` from :func:`flight_figure`, or, where nothing flew, a card saying ``why``."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    if data is None:
        fig = Figure(figsize=(7, 1.4), dpi=80)
        fig.text(0.5, 0.55, "No episodes were flown for this task, so there is no figure of them.", ha="center",
                 fontsize=11)
        fig.text(0.5, 0.25, why[:110], ha="center", fontsize=8, color="dimgray")
    else:
        fig = Figure(figsize=(11, 3.3), dpi=72)
        first, second = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1.25]})
        _draw_lengths(first, data)
        _draw_worst_course(second, data)
        first.set_title(f"{data['policy'][:70]}", fontsize=9)
        fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()
