"""Problem 2's figures on the course: a flow's samples at one state, its paths, and the number of Euler steps.

The 2-D warm-up draws its own figures (:mod:`flappy.warmup`).
"""

from __future__ import annotations

import numpy as np
import torch

from flappy.drawing import as_numpy as _as_numpy
from flappy.drawing import pyplot as _plt
from flappy.drawing import watched_sample
from flappy.figures import BC_COLOUR, FLOW_COLOUR, at_divider, shade_double_pipe
from flappy.layout import DIVIDER_HALF_HEIGHT
from flappy.physics import MAX_STEPS


def plot_samples_at_state(policy, state, n: int = 200, bc=None, seed: int = 0, bc_policy=None):
    """``n`` chunks ``(n, 20)`` sampled by ``policy`` at one double-pipe ``state (4,)``, with ``bc``'s one answer.

    ``bc`` (a BC policy, ``(1, 4) -> (1, 20)``) is drawn as a bold black line; ``bc_policy``
    is its older name.
    """
    bc = bc if bc is not None else bc_policy
    plt = _plt()
    state = torch.as_tensor(np.asarray(state, dtype=np.float32))
    batch = state.expand(n, -1).contiguous()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        samples = _as_numpy(policy(batch))
    mid = float(state[1] + state[2]) / 2
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    shade_double_pipe(ax, samples.shape[1])
    for row in samples - mid:
        ax.plot(row, color=FLOW_COLOUR, alpha=0.15, linewidth=0.8)
    ax.plot([], [], color=FLOW_COLOUR, label=f"{n} flow-matching samples")
    ends = samples[:, -1] - mid
    up, down = float(np.mean(ends >= DIVIDER_HALF_HEIGHT)), float(np.mean(ends <= -DIVIDER_HALF_HEIGHT))
    title = (f"One state, {n} samples: {up:.0%} end at gap 1, {down:.0%} at gap 2, "
             f"{1 - up - down:.0%} at the divider")
    if bc is not None:
        with torch.no_grad():
            answer = _as_numpy(bc(state[None]))[0] - mid
        ax.plot(answer, color=BC_COLOUR, linewidth=3.0, zorder=3, label="BC's one answer")
        where = "the divider" if at_divider(answer[-1]) else ("gap 1" if answer[-1] > 0 else "gap 2")
        title += f"\nBC answers this state with one chunk, ending at {where}"
    ax.set_ylim(-0.45, 0.45)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig



def flow_trajectories(policy, state, n: int = 64, seed: int = 0):
    """Run ``policy.schedule.sample`` once for ``n`` copies of ``state`` and keep the path.

    Returns ``(taus (K+1,), xs (K+1, n, 20))``: the points the sampler queried the
    network at, and its final output.
    """
    state = torch.as_tensor(np.asarray(state, dtype=np.float32))
    return watched_sample(policy.schedule, policy.model, state.expand(n, -1).contiguous(), seed)



def plot_flow_trajectories(policy, state, n: int = 64, step_of_chunk: int = -1, seed: int = 0):
    """How noise becomes an action: one chunk entry of ``n`` samples over flow time tau.

    Left: the whole flow from tau = 0; right: its last fifth, where the two gaps separate.
    """
    plt = _plt()
    taus, xs = flow_trajectories(policy, state, n, seed)
    mid = float(state[1] + state[2]) / 2
    ends = xs[-1, :, step_of_chunk]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), gridspec_kw={"width_ratios": [3, 2]})
    for ax, lo in zip(axes, (0.0, 0.8)):
        keep = taus >= lo - 1e-9
        for j in range(xs.shape[1]):
            colour = "tab:blue" if ends[j] > mid else "tab:red"
            ax.plot(taus[keep], xs[keep, j, step_of_chunk] - mid, color=colour, alpha=0.4, linewidth=0.8)
        ax.axhspan(-DIVIDER_HALF_HEIGHT, DIVIDER_HALF_HEIGHT, color="tab:green", alpha=0.25, label="divider")
        ax.set_xlabel("flow time tau (0 = noise, 1 = action)")
    axes[1].set_ylim(-0.6, 0.6)
    axes[0].set_ylabel("last target of the chunk, relative")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title("Euler steps carry each noise sample ...", fontsize=10)
    axes[1].set_title("... to one of the two gaps (blue: gap 1, red: gap 2)", fontsize=10)
    fig.tight_layout()
    return fig



def _num_steps_title(rows) -> str:
    """What the num_steps study shows, in words, from its rows."""
    first, rest = rows[0], rows[1:]
    n_eps = len(first[1].crashes)
    on_divider = first[1].crashes.count("divider")
    if rest and on_divider >= n_eps / 2 and min(r[1].mean for r in rest) > 1.5 * first[1].mean:
        steps = f"{first[0]} Euler steps land" if first[0] > 1 else "1 Euler step lands"
        others = [str(r[0]) for r in rest]
        span = f"{others[0]}-{others[-1]}" if len(others) > 1 else others[0]
        return (f"{steps} on the mean: {on_divider} of {n_eps} episodes end on the divider;\n"
                f"{span} steps choose a gap")
    return "Episode length and evaluation time against the number of Euler steps"



def plot_num_steps(rows, title: str | None = None):
    """Mean episode length and sampling time against the number of Euler steps.

    ``rows``: ``[(num_steps, EvalResult, seconds), ...]``. Each point is labelled with its
    divider crashes; the default ``title`` says what the rows show.
    """
    plt = _plt()
    rows = sorted(rows, key=lambda r: r[0])
    steps = [r[0] for r in rows]
    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    ax.errorbar(steps, [r[1].mean for r in rows], yerr=[r[1].std for r in rows], marker="o", capsize=3,
                color=FLOW_COLOUR)
    for i, (n, result, _) in enumerate(rows):
        last = i == len(rows) - 1 and len(rows) > 1
        ax.annotate(f"divider: {result.crashes.count('divider')}/{len(result.crashes)}", (n, result.mean),
                    textcoords="offset points", xytext=(-6 if last else 6, -13), ha="right" if last else "left",
                    fontsize=7, color=FLOW_COLOUR)
    ax.set_xscale("log")
    ax.set_xticks(steps, [str(s) for s in steps])
    ax.set_xlabel("Euler steps (num_steps)")
    ax.set_ylim(0, MAX_STEPS * 1.15)
    twin = ax.twinx()
    twin.plot(steps, [r[2] for r in rows], color="tab:gray", linestyle="--", marker="s", label="evaluation seconds")
    twin.set_ylim(0, max(r[2] for r in rows) * 1.15 or 1)
    ax.set_ylabel("mean episode length (± std)", color=FLOW_COLOUR)
    twin.set_ylabel("evaluation seconds (dashed)", color="tab:gray")
    ax.set_title(title or _num_steps_title(rows), fontsize=10)
    fig.tight_layout()
    return fig
