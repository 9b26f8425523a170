"""Problem 1's figures: behaviour cloning's chunks at a double pipe, and how BC fares with more data."""

from __future__ import annotations

import numpy as np
import torch

from flappy.drawing import as_numpy as _as_numpy
from flappy.drawing import pyplot as _plt
from flappy.figures import BC_COLOUR, EXPERT_COLOUR, approaching_double_pipe, at_divider, shade_double_pipe
from flappy.layout import DIVIDER_HALF_HEIGHT, DOUBLE_GAP_HEIGHT, DOUBLE_GAP_OFFSET
from flappy.physics import MAX_STEPS


def _final_target_histogram(ax, expert_ends, predicted_ends=None, label="BC prediction", other_colour=BC_COLOUR):
    """Horizontal histograms of the chunks' last targets, on the same height axis as the chunks."""
    bins = np.linspace(-0.5, 0.5, 41)
    ax.axhspan(-DIVIDER_HALF_HEIGHT, DIVIDER_HALF_HEIGHT, color="tab:green", alpha=0.35)
    for sign in (1, -1):
        centre = sign * DOUBLE_GAP_OFFSET
        ax.axhspan(centre - DOUBLE_GAP_HEIGHT / 2, centre + DOUBLE_GAP_HEIGHT / 2, color="tab:blue", alpha=0.15)
    weights = np.full(len(expert_ends), 1 / max(len(expert_ends), 1))
    ax.hist(expert_ends, bins=bins, weights=weights, orientation="horizontal", color=EXPERT_COLOUR, alpha=0.8,
            label="expert")
    if predicted_ends is not None:
        weights = np.full(len(predicted_ends), 1 / max(len(predicted_ends), 1))
        ax.hist(predicted_ends, bins=bins, weights=weights, orientation="horizontal", color=other_colour, alpha=0.75,
                label=label)
    ax.set_xlabel("share of the chunks")
    ax.set_title("where the chunks end (step 20)", fontsize=10)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.9)



def plot_chunks_at_double_pipe(demos, predict=None, label: str = "BC prediction", max_lines: int = 150,
                               histogram: bool = True):
    """Expert chunks ``(k, 20)`` at double-pipe states (two bundles) and, if given, ``predict(states)``'s in bold.

    Heights are drawn relative to each pipe's midpoint, so every pipe lines up:
    the divider is the green band around 0, the gaps the blue bands. With ``histogram``
    a second panel counts where the chunks end (their last target): the expert's two
    modes, and the prediction's between them.
    """
    plt = _plt()
    index = approaching_double_pipe(demos)
    rng = np.random.default_rng(0)
    index = rng.choice(index, size=min(max_lines, len(index)), replace=False)
    states = demos.states[index]
    mid = (states[:, 1:2] + states[:, 2:3]) / 2
    expert = demos.actions[index] - mid
    if histogram:
        fig, (ax, hist_ax) = plt.subplots(1, 2, figsize=(9, 3.8), sharey=True,
                                          gridspec_kw={"width_ratios": [2.2, 1]})
    else:
        fig, ax = plt.subplots(figsize=(6, 3.8))
    shade_double_pipe(ax, demos.actions.shape[1])
    predicted = None
    if predict is not None:
        with torch.no_grad():
            predicted = _as_numpy(predict(torch.from_numpy(states))) - mid
        steps = np.arange(predicted.shape[1])
        low, median, high = np.percentile(predicted, [10, 50, 90], axis=0)
        ax.fill_between(steps, low, high, color=BC_COLOUR, alpha=0.2, linewidth=0, zorder=2,
                        label=f"{label}: 10-90 % of the states")
    for row in expert:
        ax.plot(row, color=EXPERT_COLOUR, alpha=0.35, linewidth=0.8, zorder=3)
    ax.plot([], [], color=EXPERT_COLOUR, label="expert chunks")
    if predicted is not None:
        ax.plot(steps, median, color=BC_COLOUR, linewidth=3.2, zorder=4, label=f"{label}: median")
    ax.set_ylim(-0.5, 0.5)
    ax.set_title("chunks planned as the bird nears a double pipe", fontsize=10)
    ax.legend(loc="upper center", fontsize=7, ncol=3, framealpha=0.9, columnspacing=1.0)
    if histogram:
        _final_target_histogram(hist_ax, expert[:, -1], None if predicted is None else predicted[:, -1], label)
    expert_split = f"the expert's {len(expert)} chunks end in the two gaps ({np.mean(expert[:, -1] > 0):.0%} up)"
    if predicted is not None:
        fig.suptitle(f"At a double pipe {expert_split};\n{label} ends at the divider in "
                     f"{np.mean(at_divider(predicted[:, -1])):.0%} of the same states", fontsize=11)
    else:
        fig.suptitle(f"At a double pipe {expert_split}", fontsize=11)
    fig.tight_layout()
    return fig



def plot_bc_data_study(results: dict):
    """Does more data rescue BC? ``results``: ``{n_demo_episodes: EvalResult}`` of BC trained on that many.

    Left: mean ± std episode length for each data size (the expert flies all 1000 steps).
    Right: how the episodes ended, as shares: on the divider, another crash, survived.
    """
    plt = _plt()
    sizes = sorted(results)
    rows = [results[k] for k in sizes]
    labels = [f"{k:,}" for k in sizes]
    x = np.arange(len(sizes))
    fig, (ax, share_ax) = plt.subplots(1, 2, figsize=(9.5, 3.6), gridspec_kw={"width_ratios": [1.2, 1]})
    ax.bar(x, [r.mean for r in rows], 0.6, yerr=[r.std for r in rows], capsize=5, color="0.45",
           error_kw={"elinewidth": 1.2})
    for i, r in enumerate(rows):
        ax.text(i, min(r.mean + r.std, MAX_STEPS * 0.93) + 25, f"{r.mean:.0f} ± {r.std:.0f}", ha="center",
                va="bottom", fontsize=8)
    ax.axhline(MAX_STEPS, color=EXPERT_COLOUR, linestyle="--", linewidth=1.2, label=f"expert: {MAX_STEPS} (every episode)")
    ax.set_xticks(x, labels)
    ax.set_xlabel("demonstration episodes BC is trained on")
    ax.set_ylabel("episode length (mean ± std)")
    ax.set_ylim(0, MAX_STEPS * 1.15)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("episode length", fontsize=10)
    divider = np.array([r.crashes.count("divider") / len(r.crashes) for r in rows])
    survived = np.array([r.crashes.count(None) / len(r.crashes) for r in rows])
    other = 1 - divider - survived
    share_ax.bar(x, divider, 0.6, color="tab:green", label="crashed on the divider")
    share_ax.bar(x, other, 0.6, bottom=divider, color="0.6", label="other crash")
    share_ax.bar(x, survived, 0.6, bottom=divider + other, color="tab:blue", alpha=0.35, label="survived 1000 steps")
    for i, (d, r) in enumerate(zip(divider, rows)):
        share_ax.text(i, d / 2, f"{r.crashes.count('divider')}/{len(r.crashes)}", ha="center", va="center",
                      fontsize=8, color="white" if d > 0.15 else "black")
    share_ax.set_xticks(x, labels)
    share_ax.set_xlabel("demonstration episodes BC is trained on")
    share_ax.set_ylabel("share of the episodes")
    share_ax.set_ylim(0, 1)
    share_ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    share_ax.set_title("how the episodes ended", fontsize=10)
    best = max(rows, key=lambda r: r.mean)
    verdict = "No" if best.mean < 0.9 * MAX_STEPS else "Partly"
    fig.suptitle(f"Does more data rescue BC? {verdict}: its best mean is {best.mean:.0f} of {MAX_STEPS} steps,\n"
                 f"and trained on {labels[-1]} episodes it ends {divider[-1]:.0%} of its episodes on the divider",
                 fontsize=10)
    fig.tight_layout()
    return fig
