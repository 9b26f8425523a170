"""Figures for the notebooks: courses, loss curves, chunks at a double pipe, flows, crash causes.

Every function draws into a new matplotlib figure and returns it, so a notebook
cell shows it once and a script can save it.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import torch

from flappy.env import FlappyEnv
from flappy.layout import DIVIDER_HALF_HEIGHT, DOUBLE_GAP_HEIGHT, DOUBLE_GAP_OFFSET


def _plt():
    import matplotlib.pyplot as plt

    return plt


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


def _shade_double_pipe(ax, length: int):
    ax.axhspan(-DIVIDER_HALF_HEIGHT, DIVIDER_HALF_HEIGHT, color="tab:green", alpha=0.35, label="divider")
    for sign in (1, -1):
        centre = sign * DOUBLE_GAP_OFFSET
        ax.axhspan(centre - DOUBLE_GAP_HEIGHT / 2, centre + DOUBLE_GAP_HEIGHT / 2, color="tab:blue", alpha=0.15, label="gaps" if sign > 0 else None)
    ax.set_xlim(0, length - 1)
    ax.set_xlabel("step of the chunk")
    ax.set_ylabel("height relative to the divider's middle")


def plot_chunks_at_double_pipe(demos, predict=None, label: str = "BC prediction", max_lines: int = 150):
    """Expert chunks at double-pipe states (two clusters) and, if given, ``predict(states)``'s chunks.

    Heights are drawn relative to each pipe's midpoint, so every pipe lines up:
    the divider is the green band around 0, the gaps the blue bands.
    """
    plt = _plt()
    index = approaching_double_pipe(demos)
    rng = np.random.default_rng(0)
    index = rng.choice(index, size=min(max_lines, len(index)), replace=False)
    states = demos.states[index]
    mid = (states[:, 1:2] + states[:, 2:3]) / 2
    fig, ax = plt.subplots(figsize=(6, 3.5))
    _shade_double_pipe(ax, demos.actions.shape[1])
    for row in demos.actions[index] - mid:
        ax.plot(row, color="tab:orange", alpha=0.25, linewidth=0.8)
    ax.plot([], [], color="tab:orange", label="expert chunks")
    if predict is not None:
        predicted = _as_numpy(predict(torch.from_numpy(states))) - mid
        for row in predicted:
            ax.plot(row, color="black", alpha=0.3, linewidth=0.8)
        ax.plot([], [], color="black", label=label)
    ax.set_title("Chunks planned as the bird nears a double pipe")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


def _as_numpy(x) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


def plot_samples_at_state(policy, state, n: int = 200, bc_policy=None, seed: int = 0):
    """``n`` chunks sampled by ``policy`` at one double-pipe ``state (4,)``, with BC's one answer."""
    plt = _plt()
    state = torch.as_tensor(np.asarray(state, dtype=np.float32))
    batch = state.expand(n, -1).contiguous()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        samples = _as_numpy(policy(batch))
    mid = float(state[1] + state[2]) / 2
    fig, ax = plt.subplots(figsize=(6, 3.5))
    _shade_double_pipe(ax, samples.shape[1])
    for row in samples - mid:
        ax.plot(row, color="tab:purple", alpha=0.15, linewidth=0.8)
    ax.plot([], [], color="tab:purple", label=f"{n} flow-matching samples")
    if bc_policy is not None:
        ax.plot(_as_numpy(bc_policy(state[None]))[0] - mid, color="black", linewidth=2.5, label="BC prediction")
    up = float(np.mean(samples[:, -1] > mid))
    ax.set_title(f"One state, many samples: {up:.0%} aim at gap 1, {1 - up:.0%} at gap 2")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


class _RecordingModel(torch.nn.Module):
    """Wraps a velocity network and keeps every ``(x, t)`` it is queried with."""

    def __init__(self, model):
        super().__init__()
        self.model = model
        self.calls = []

    def forward(self, x, state, t):
        self.calls.append((x.detach().clone(), t.detach().clone()))
        return self.model(x, state, t)


def flow_trajectories(policy, state, n: int = 64, seed: int = 0):
    """Run ``policy.schedule.sample`` once for ``n`` copies of ``state`` and keep the path.

    Returns ``(taus (K+1,), xs (K+1, n, 20))``: the points the sampler queried the
    network at, and its final output.
    """
    state = torch.as_tensor(np.asarray(state, dtype=np.float32))
    recorder = _RecordingModel(policy.model)
    with torch.random.fork_rng(devices=[]), torch.no_grad():
        torch.manual_seed(seed)
        final = policy.schedule.sample(recorder, state.expand(n, -1).contiguous())
    taus = [float(t.reshape(-1)[0]) for _, t in recorder.calls] + [1.0]
    xs = [x for x, _ in recorder.calls] + [final]
    return np.array(taus), torch.stack(xs).numpy()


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


def plot_crash_causes(results: dict):
    """Bar chart of how episodes ended, one group per named :class:`~flappy.rollout.EvalResult`."""
    plt = _plt()
    causes = ["survived", "divider", "pipe", "floor", "ceiling"]
    fig, ax = plt.subplots(figsize=(6, 3))
    width = 0.8 / max(len(results), 1)
    for i, (name, result) in enumerate(results.items()):
        counts = Counter("survived" if c is None else c for c in result.crashes)
        ax.bar(np.arange(len(causes)) + i * width, [counts.get(c, 0) for c in causes], width, label=name)
    ax.set_xticks(np.arange(len(causes)) + width * (len(results) - 1) / 2, causes)
    ax.set_ylabel("episodes")
    ax.set_title("How the episodes ended")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_num_steps(rows):
    """Mean episode length and sampling time against the number of Euler steps.

    ``rows``: ``[(num_steps, EvalResult, seconds), ...]``.
    """
    plt = _plt()
    steps = [r[0] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.errorbar(steps, [r[1].mean for r in rows], yerr=[r[1].std for r in rows], marker="o", capsize=3)
    ax.set_xscale("log")
    ax.set_xticks(steps, [str(s) for s in steps])
    ax.set_xlabel("Euler steps (num_steps)")
    ax.set_ylabel("mean episode length")
    twin = ax.twinx()
    twin.plot(steps, [r[2] for r in rows], color="tab:gray", linestyle="--", marker="s")
    twin.set_ylabel("evaluation seconds", color="tab:gray")
    ax.set_title("More Euler steps: better samples, slower policy")
    fig.tight_layout()
    return fig
