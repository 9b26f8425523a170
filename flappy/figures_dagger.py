"""Problem 3's figures: how far a learner drifts from the expert's states, and DAgger's iterations; in the
tilt setting, how its tilt grows and where its states go."""

from __future__ import annotations

import numpy as np

from flappy.drawing import pyplot as _plt
from flappy.figures import BC_COLOUR, EXPERT_COLOUR
from flappy.physics import MAX_STEPS


def height_off_the_expert(learner, expert) -> np.ndarray:
    """Per row of ``learner`` (a Visited), its bird's height minus the expert's at the same step of the same
    course, (N,); ``expert`` is the expert's Visited on the same courses (same seed). The bird flies at
    constant speed, so the same step is the same place; past the expert's last step the value is NaN."""
    off = np.full(len(learner), np.nan, dtype=np.float32)
    for episode in np.unique(learner.episode):
        mine = np.flatnonzero(learner.episode == episode)
        theirs = np.flatnonzero(expert.episode == episode)
        n = min(len(mine), len(theirs))
        off[mine[:n]] = learner.states[mine[:n], 3] - expert.states[theirs[:n], 3]
    return off



def plot_state_drift(learner, expert, train_states, label: str = "the learner", episodes: int = 5):
    """Covariate shift in two panels; ``learner`` and ``expert`` are Visited records of the same courses.

    Left: the learner's height minus the expert's at the same place, step by step, for the
    first ``episodes`` episodes (a cross where it crashed). Right: the pipes' gap heights
    and the bird's heights the learner met, over those in its training data ``train_states (M, 4)``.
    """
    plt = _plt()
    fig, (path_ax, seen_ax) = plt.subplots(1, 2, figsize=(10.5, 3.8), gridspec_kw={"width_ratios": [1.3, 1]})
    off = height_off_the_expert(learner, expert)
    worst = []
    for n, episode in enumerate(np.unique(learner.episode)):
        rows = learner.episode == episode
        crashed = rows.sum() < MAX_STEPS
        if crashed:
            worst.append(float(np.nanmax(np.abs(off[rows][-30:]))))
        if n < episodes:
            path_ax.plot(off[rows], color=BC_COLOUR, linewidth=1, alpha=0.8, label=label if n == 0 else None)
            if crashed:
                path_ax.plot(rows.sum() - 1, off[rows][-1], "x", color="tab:red", markersize=8,
                             label="crash" if not path_ax.get_legend_handles_labels()[1].count("crash") else None)
    path_ax.axhline(0, color=EXPERT_COLOUR, linewidth=1.5, label="the expert on the same course")
    path_ax.set_xlabel("step of the episode")
    path_ax.set_ylabel("height minus the expert's")
    path_ax.legend(fontsize=8, loc="lower left")
    path_ax.set_title("off the expert's path", fontsize=10)
    seen_ax.scatter(learner.states[:, 1], learner.states[:, 3], s=3, color=BC_COLOUR, alpha=0.25,
                    label=f"visited by {label}")
    seen_ax.scatter(train_states[:, 1], train_states[:, 3], s=6, color=EXPERT_COLOUR, label="its training data")
    seen_ax.set_xlabel("height of the next pipe's gap 1")
    seen_ax.set_ylabel("height of the bird")
    seen_ax.legend(fontsize=8, loc="upper left", markerscale=3)
    data_gaps, met_gaps = np.unique(np.round(train_states[:, 1], 4)), np.unique(np.round(learner.states[:, 1], 4))
    seen_ax.set_title(f"its data showed {len(data_gaps)} pipes; it met {len(met_gaps)}", fontsize=10)
    if worst:
        fig.suptitle(f"{label}: {len(worst)} of {len(np.unique(learner.episode))} episodes crashed, a median "
                     f"{np.median(worst):.2f} off the expert's height in their last 30 steps", fontsize=10)
    fig.tight_layout()
    return fig



def plot_dagger_progress(history, bc_results: dict | None = None):
    """DAgger's learners by iteration and by expert labels, beside BC given as many labels.

    ``history``: :class:`flappy.dagger.DaggerIteration` rows; ``bc_results``: ``{labels: EvalResult}``
    of BC trained on that many of the expert's own (state, chunk) pairs.
    """
    plt = _plt()
    fig, (it_ax, label_ax) = plt.subplots(1, 2, figsize=(10, 3.6))
    iterations = [h.iteration for h in history]
    means = np.array([h.result.mean for h in history])
    stds = np.array([h.result.std for h in history])
    labels = [h.labels for h in history]
    it_ax.errorbar(iterations, means, yerr=stds, marker="o", capsize=4, color="tab:blue", label="DAgger")
    it_ax.axhline(MAX_STEPS, color=EXPERT_COLOUR, linestyle="--", linewidth=1.2, label="expert")
    it_ax.set_xticks(iterations, ["BC start" if i == 0 else str(i) for i in iterations])
    it_ax.set_xlabel("DAgger iteration")
    it_ax.set_ylabel("episode length (mean ± std)")
    it_ax.set_ylim(0, MAX_STEPS * 1.15)
    it_ax.legend(fontsize=8, loc="lower right")
    label_ax.errorbar(labels, means, yerr=stds, marker="o", capsize=4, color="tab:blue",
                      label="DAgger: labels at the learner's states")
    if bc_results:
        sizes = sorted(bc_results)
        label_ax.errorbar(sizes, [bc_results[n].mean for n in sizes], yerr=[bc_results[n].std for n in sizes],
                          marker="s", markersize=4, capsize=3, color=BC_COLOUR, linestyle="--",
                          label="BC: as many of the expert's own pairs")
    label_ax.axhline(MAX_STEPS, color=EXPERT_COLOUR, linestyle="--", linewidth=1.2)
    label_ax.xaxis.set_major_formatter(_thousands())
    label_ax.set_xlabel("expert labels trained on")
    label_ax.set_ylabel("episode length (mean ± std)")
    label_ax.set_ylim(0, MAX_STEPS * 1.15)
    label_ax.legend(fontsize=8, loc="lower right")
    from flappy.dagger import FLIES_THE_COURSE

    first = next((h for h in history if h.result.mean >= FLIES_THE_COURSE), None)
    fig.suptitle("DAgger " + (f"flies the course from iteration {first.iteration}, on {first.labels:,} labels"
                              if first else f"does not reach {FLIES_THE_COURSE:g} in these iterations"), fontsize=10)
    fig.tight_layout()
    return fig



def _thousands():
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(lambda value, _: f"{value:,.0f}")


def plot_tilt_drift(runs: dict, episodes: int = 5, steps: int = 300):
    """Errors that compound: the tilt, step by step, of a few episodes of each learner (their first ``steps``).

    ``runs``: ``{label: Visited}`` of the tilt setting (e.g. BC's learner and DAgger's last, on
    the same courses). The tilt axis is logarithmic, so a tilt that grows by a constant factor
    per step is a straight line; the dashed line is the limit past which the bird tips over.
    """
    from flappy.env_tilt import tilt_from_states
    from flappy.physics import TILT_LIMIT

    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    colours = [BC_COLOUR, "tab:blue", "tab:green", "tab:purple"]
    for (label, visited), colour in zip(runs.items(), colours):
        tilt, _ = tilt_from_states(visited.states)
        ends = []
        for n, episode in enumerate(np.unique(visited.episode)[:episodes]):
            rows = visited.episode == episode
            ax.plot(np.maximum(np.abs(tilt[rows]), 1e-4), color=colour, linewidth=1, alpha=0.8,
                    label=label if n == 0 else None)
            ends.append(int(rows.sum()))
        if ends and max(ends) < MAX_STEPS:
            ax.plot(np.array(ends) - 1, [TILT_LIMIT] * len(ends), "x", color="tab:red", markersize=8)
    ax.axhline(TILT_LIMIT, color="tab:red", linestyle="--", linewidth=1, label="tipped over")
    ax.set_yscale("log")
    ax.set_xlim(0, steps)
    ax.set_xlabel(f"step of the episode (the first {steps})")
    ax.set_ylabel("|tilt| (radians)")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("off level: the learner's own errors, left to grow", fontsize=10)
    fig.tight_layout()
    return fig


def plot_tilt_states(demo_states, visited, labels, label: str = "BC's learner"):
    """Where BC's learner goes: its states in the tilt's phase plane over the demonstrations' states.

    ``demo_states (M, 6)``: the expert's demonstrations; ``visited``: the learner's Visited of
    the tilt setting; ``labels (N, 20)``: the expert's chunks at those states (DAgger's
    labels), drawn as the colour of their first torque command (0.5 is none).
    """
    from flappy.env_tilt import tilt_from_states

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    demo_tilt, demo_rate = tilt_from_states(demo_states)
    tilt, rate = tilt_from_states(visited.states)
    shown = ax.scatter(tilt, rate, c=np.asarray(labels)[:, 0], cmap="coolwarm", vmin=0.0, vmax=1.0, s=6,
                       label=f"visited by {label}, coloured by the expert's label there")
    ax.scatter(demo_tilt, demo_rate, s=4, color="black", label="the expert's demonstrations")
    fig.colorbar(shown, ax=ax, label="the expert's first torque command")
    ax.set_xlabel("tilt (radians)")
    ax.set_ylabel("tilt rate (rad/s)")
    ax.legend(fontsize=8, loc="upper left", markerscale=2)
    ax.set_title(f"the demonstrations span tilts of ±{np.abs(demo_tilt).max():.2f}; {label} reached "
                 f"±{np.abs(tilt).max():.2f}", fontsize=10)
    fig.tight_layout()
    return fig


def plot_label_budget(runs: dict, title: str = "the tilting bird"):
    """DAgger against BC per expert label, over training seeds: mean episode length against labels trained on.

    ``runs``: ``{training seed: (history, bc_results)}``, ``history`` the :class:`flappy.dagger.DaggerIteration`
    rows of one DAgger run and ``bc_results`` ``{labels: EvalResult}`` of BC on as many of the expert's own
    pairs (:func:`flappy.dagger.as_many_pairs`). One line per seed and method.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.8))
    for n, (seed, (history, bc_results)) in enumerate(sorted(runs.items())):
        labels = [h.labels for h in history]
        ax.plot(labels, [h.result.mean for h in history], marker="o", color="tab:blue", alpha=0.9,
                label="DAgger: labels at the learner's states" if n == 0 else None)
        sizes = sorted(bc_results)
        ax.plot(sizes, [bc_results[s].mean for s in sizes], marker="s", markersize=4, linestyle="--",
                color=BC_COLOUR, alpha=0.9, label="BC: as many of the expert's own pairs" if n == 0 else None)
        ax.annotate(f"seed {seed}", (labels[-1], history[-1].result.mean), textcoords="offset points",
                    xytext=(4, -12 - 10 * n), fontsize=7, color="tab:blue")
    ax.axhline(MAX_STEPS, color=EXPERT_COLOUR, linestyle=":", linewidth=1.2, label="the expert")
    ax.xaxis.set_major_formatter(_thousands())
    ax.set_xlabel("expert labels trained on")
    ax.set_ylabel("mean episode length")
    ax.set_ylim(0, MAX_STEPS * 1.12)
    ax.legend(fontsize=8, loc="center right")
    ax.set_title(f"{title}: DAgger and BC per label, {len(runs)} training seeds", fontsize=10)
    fig.tight_layout()
    return fig
