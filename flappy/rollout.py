"""Running policies: batched evaluation in lock-step, and single recorded rollouts.

A *policy* maps states ``(B, 4)`` to chunks of target heights ``(B, 20)`` (in the tilt
setting, states ``(B, 6)`` to chunks of torque commands, :mod:`flappy.env_tilt`):

* a ``torch.nn.Module`` gets a float32 tensor on its own device (called under
  ``torch.no_grad()``);
* any other callable gets a float32 numpy array;
* an :class:`~flappy.expert.Expert` (or the tilt's ``BalancingExpert``) is given the
  environments themselves.

It may return numpy or torch, any float dtype. Each chunk's first ``EXECUTE_STEPS``
targets are executed before the policy is asked again (receding horizon).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flappy.env import FlappyEnv
from flappy.layout import episode_seeds
from flappy.physics import ACTION_CHUNK, ACTION_TOLERANCE, EXECUTE_STEPS, MAX_STEPS
from flappy.settings import EXPERTS, check_setting, make_env

EVAL_SALT = 2  # evaluation episodes are drawn apart from demonstration episodes
DEFAULT_EVAL_SEED = 0


@dataclass
class EvalResult:
    """Outcome of :func:`evaluate`: per-episode lengths ``(n,)`` and crash causes."""

    mode: str
    seed: int
    lengths: np.ndarray
    crashes: list = field(default_factory=list)
    pipes_passed: np.ndarray | None = None
    crash_pipe_kinds: list = field(default_factory=list)  # 'single' / 'double' pipe ahead at a crash, else None
    paths: list | None = None  # with evaluate(record_paths=True): each episode's bird positions (T_i + 1, 2), (x, y)

    @property
    def mean(self) -> float:
        return float(np.mean(self.lengths))

    @property
    def std(self) -> float:
        return float(np.std(self.lengths))

    @property
    def crash_counts(self) -> Counter:
        """How many episodes ended on each cause ('floor', 'pipe', 'divider', ...; None = survived)."""
        return Counter(self.crashes)

    def endings(self) -> Counter:
        """Episodes by how they ended: ``"survived"``, or the pipe ahead at the crash: ``"single"``,
        ``"double: divider"``, ``"double: other"``, ``"none"`` (floor or ceiling between pipes), and in the
        tilt setting ``"tipped over"``."""
        return Counter(self.episode_endings())

    def episode_endings(self) -> list[str]:
        """How each episode ended, ``(n,)``, in the words of :meth:`endings`."""
        kinds = list(self.crash_pipe_kinds) or [None] * len(self.crashes)
        endings = []
        for crash, kind in zip(self.crashes, kinds):
            if crash is None:
                endings.append("survived")
            elif crash == "tilt":
                endings.append("tipped over")
            elif kind == "double":
                endings.append("double: divider" if crash == "divider" else "double: other")
            else:
                endings.append("single" if kind == "single" else "none")
        return endings

    def summary(self) -> str:
        causes = ", ".join(f"{k}: {v}" for k, v in sorted(self.crash_counts.items(), key=str) if k is not None)
        at_single = self.crash_pipe_kinds.count("single")
        if at_single:
            causes += f"; {at_single} of them at single pipes"
        return f"{self.mean:.1f} ± {self.std:.1f} over {len(self.lengths)} episodes" + (
            f" (crashes: {causes})" if causes else ""
        )


def chunk_function(policy) -> Callable:
    """Wrap ``policy`` as ``f(states (B, 4) float32 numpy, envs) -> (B, 20) float32 numpy``."""
    if isinstance(policy, EXPERTS):
        return lambda states, envs: policy.plan_batch(envs)
    if not callable(policy):
        raise TypeError(
            f"the policy must be callable (states (B, 4) -> chunks (B, 20)), got {type(policy).__name__}"
        )
    import torch

    if isinstance(policy, torch.nn.Module):
        try:
            device = next(policy.parameters()).device
        except StopIteration:
            device = torch.device("cpu")

        def call_module(states, envs):
            with torch.no_grad():
                return check_chunks(policy(torch.from_numpy(states).to(device)), len(states))

        return call_module
    return lambda states, envs: check_chunks(policy(states), len(states))


def check_chunks(chunks, batch: int) -> np.ndarray:
    """The policy's output as a float32 array (B, 20), or a ValueError that says what is wrong."""
    if hasattr(chunks, "detach"):
        chunks = chunks.detach().cpu().numpy()
    chunks = np.asarray(chunks)
    if chunks.dtype.kind != "f":
        raise ValueError(
            f"the policy returned dtype {chunks.dtype}; it must return floating-point target heights "
            "(float32 is best)"
        )
    if chunks.shape != (batch, ACTION_CHUNK):
        raise ValueError(
            f"the policy returned shape {tuple(chunks.shape)} for {batch} states; it must return "
            f"({batch}, {ACTION_CHUNK}): one chunk of ACTION_CHUNK = {ACTION_CHUNK} target heights per state"
        )
    if not np.all(np.isfinite(chunks)):
        raise ValueError("the policy returned NaN or infinite target heights")
    lo, hi = float(chunks.min(initial=0.0)), float(chunks.max(initial=1.0))
    if lo < -ACTION_TOLERANCE or hi > 1.0 + ACTION_TOLERANCE:
        raise ValueError(
            f"the policy returned target heights in [{lo:.3g}, {hi:.3g}], outside [0, 1]: "
            "clamp the chunk, e.g. x.clamp(0, 1)"
        )
    return np.clip(chunks, 0.0, 1.0).astype(np.float32, copy=False)


def _torch_seeded(seed: int):
    """A context in which torch's global RNG is seeded, restored afterwards."""
    import torch

    class _Seeded:
        def __enter__(self):
            self._fork = torch.random.fork_rng(devices=[])
            self._fork.__enter__()
            torch.manual_seed(seed)

        def __exit__(self, *exc):
            return self._fork.__exit__(*exc)

    return _Seeded()


def evaluate(
    policy,
    mode: str = "hard",
    n_episodes: int = 50,
    seed: int = DEFAULT_EVAL_SEED,
    progress: bool = True,
    execute_steps: int = EXECUTE_STEPS,
    record_paths: bool = False,
) -> EvalResult:
    """Run ``n_episodes`` episodes in lock-step, querying ``policy`` once for all live ones.

    The same ``seed`` gives the same courses (and the same torch random numbers), so
    two policies evaluated with one seed are compared on identical episodes.
    ``record_paths`` keeps where each bird flew (:attr:`EvalResult.paths`).
    """
    check_setting(mode)
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")
    if not 1 <= execute_steps <= ACTION_CHUNK:
        raise ValueError(f"execute_steps must lie in [1, {ACTION_CHUNK}], got {execute_steps}")
    act = chunk_function(policy)
    envs = [make_env(mode) for _ in range(n_episodes)]
    obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, episode_seeds(seed, n_episodes, salt=EVAL_SALT))])
    paths = [[env.bird_position] for env in envs] if record_paths else None
    from flappy.progress import progress_bar

    live = list(range(n_episodes))
    episodes = f"{n_episodes} episode{'' if n_episodes == 1 else 's'}"
    # The episodes run side by side, so the bar counts the step they have all reached.
    with progress_bar(MAX_STEPS, f"evaluating on {mode}", enabled=progress, finished=episodes) as bar:
        with _torch_seeded(seed):
            while live:
                chunks = act(obs[live], [envs[i] for i in live])
                for k in range(execute_steps):
                    still = []
                    for row, i in enumerate(live):
                        obs[i], _, terminated, truncated, _ = envs[i].advance(float(chunks[row, k]))
                        if paths is not None:
                            paths[i].append(envs[i].bird_position)
                        if not (terminated or truncated):
                            still.append(i)
                    if len(still) < len(live):
                        alive = set(still)
                        keep = [row for row, i in enumerate(live) if i in alive]
                        chunks = chunks[keep]
                        live = still
                    bar.update(1)
                    bar.set_postfix_str(f"{len(live)} of {episodes} flying", refresh=False)
                    if not live:
                        break
    return EvalResult(
        mode=mode,
        seed=int(seed),
        lengths=np.array([env.steps for env in envs]),
        crashes=[env.crash for env in envs],
        pipes_passed=np.array([env.pipes_passed for env in envs]),
        # A bird that tipped over crashed into no pipe: its kind is None, as between pipes.
        crash_pipe_kinds=[_pipe_kind(env) if env.crash not in (None, "tilt") else None for env in envs],
        paths=None if paths is None else [np.array(path, dtype=np.float32) for path in paths],
    )


def _pipe_kind(env: FlappyEnv) -> str:
    return "double" if env.layout.pipes[env.next_pipe_index()].is_double else "single"


@dataclass
class Rollout:
    """One recorded episode: frames ``(T, H, W, 3)``, states ``(T, 4)``, the plan in force each step."""

    frames: list
    states: np.ndarray
    plans: np.ndarray  # (T, 20): the chunk being executed at each step
    length: int
    crash: str | None
    layout: object
    path: np.ndarray  # (T + 1, 2): the bird's (x, y) at the start and after each step, as evaluate's paths

    def animate(self, every: int = 2, title: str | None = None, last: int | None = None):
        """Notebook animation of the rollout; ``last`` keeps only the final frames."""
        from flappy.render import animate

        frames = self.frames if last is None else self.frames[-last:]
        return animate(frames, every=every, title=title)


def record_rollout(
    policy,
    mode: str = "hard",
    seed: int = DEFAULT_EVAL_SEED,
    episode: int = 0,
    max_steps: int = MAX_STEPS,
    render: bool = True,
) -> Rollout:
    """Run episode ``episode`` of :func:`evaluate`'s seed ``seed`` alone, keeping frames and plans."""
    check_setting(mode)
    act = chunk_function(policy)
    env = make_env(mode)
    obs, _ = env.reset(seed=episode_seeds(seed, episode + 1, salt=EVAL_SALT)[episode])
    states, plans, frames, path = [], [], [], [env.bird_position]
    with _torch_seeded(seed):
        while not env.done and env.steps < max_steps:
            chunk = act(obs[None, :], [env])[0]
            for k in range(EXECUTE_STEPS):
                states.append(obs.copy())
                plans.append(chunk)
                if render:
                    frames.append(env.render_frame(plan=chunk[k:]))
                obs, _, terminated, truncated, _ = env.advance(float(chunk[k]))
                path.append(env.bird_position)
                if terminated or truncated or env.steps >= max_steps:
                    break
    if render:
        frames.append(env.render_frame())
    return Rollout(
        frames=frames,
        states=np.array(states, dtype=np.float32),
        plans=np.array(plans, dtype=np.float32),
        length=env.steps,
        crash=env.crash,
        layout=env.layout,
        path=np.array(path, dtype=np.float32),
    )
