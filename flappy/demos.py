"""Expert demonstrations: (state, chunk) pairs, one per step, cached on disk.

``collect_demos(mode, n_episodes, seed)`` runs the expert on ``n_episodes`` fresh
courses and records, at every step, the observation and the 20-step chunk the
expert planned there. Results are cached under a key of the arguments and a
fingerprint of the environment's and expert's source, so a notebook that is run
again loads them instead of collecting them again, and a change to the physics
can never serve stale demonstrations.

The cache folder is ``$FLAPPY_CACHE_DIR``, else ``$XDG_CACHE_HOME/flappy``, else
``~/.cache/flappy``. ``prepare_demos(specs)`` fills it ahead of time (the grader does,
once per machine, so that no notebook it runs has to collect them again).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flappy.files import atomic_open, source_digest
from flappy.layout import episode_seeds
from flappy.physics import ACTION_CHUNK, ENV_VERSION, MAX_STEPS, TILT_ENV_VERSION
from flappy.settings import STATE_DIMS, check_setting, default_rule, make_env, make_expert

DEMO_SALT = 1  # demonstration courses never coincide with evaluation courses
# A bird this close to a double pipe (in pipe spacings, the state's first number) is where the expert's
# choice of gap shows: the pairs flow matching must learn to split (``choice_pairs``).
CHOICE_NEAR = 0.4


def choice_pairs(states) -> np.ndarray:
    """Which of ``states (N, 4)`` approach a double pipe within ``CHOICE_NEAR``: a bool mask ``(N,)``."""
    states = np.asarray(states)
    return (np.abs(states[:, 1] - states[:, 2]) > 1e-6) & (states[:, 0] < CHOICE_NEAR)


@dataclass
class Demos:
    """Demonstrations: ``states (N, 4)`` (``(N, 6)`` in the tilt setting), ``actions (N, 20)`` float32,
    ``episode (N,)`` index."""

    states: np.ndarray
    actions: np.ndarray
    episode: np.ndarray
    mode: str
    seed: int

    def __post_init__(self):
        n = len(self.states)
        state_dim = STATE_DIMS[check_setting(self.mode)]
        if self.states.shape != (n, state_dim) or self.actions.shape != (n, ACTION_CHUNK) or self.episode.shape != (n,):
            raise ValueError(
                f"inconsistent demonstrations: states {self.states.shape}, actions {self.actions.shape}, "
                f"episode {self.episode.shape}"
            )

    def __len__(self) -> int:
        return len(self.states)

    @property
    def n_episodes(self) -> int:
        return int(self.episode.max()) + 1 if len(self.episode) else 0

    @property
    def episode_starts(self) -> np.ndarray:
        """Index of the first sample of each episode, shape (n_episodes,)."""
        return np.flatnonzero(np.r_[True, self.episode[1:] != self.episode[:-1]])


def code_fingerprint() -> str:
    """Short hash of the code that decides what a demonstration contains."""
    names = ("physics.py", "env.py", "env_tilt.py", "layout.py", "expert.py", "expert_tilt.py", "settings.py",
             "demos.py")
    return source_digest(*names, salt=f"{ENV_VERSION}.{TILT_ENV_VERSION}").hexdigest()[:12]


def cache_dir() -> Path:
    """The folder demonstrations are cached in (created on first use)."""
    root = os.environ.get("FLAPPY_CACHE_DIR")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "flappy"


def cache_path(mode: str, n_episodes: int, seed: int = 0, rule: str | None = None) -> Path:
    """Where ``collect_demos(mode, n_episodes, seed, rule)`` keeps its demonstrations."""
    rule = rule or default_rule(mode)
    return cache_dir() / f"demos-{mode}-{rule}-n{n_episodes}-seed{seed}-{code_fingerprint()}.npz"


def prepare_demos(specs, progress: bool = True) -> list[Path]:
    """Collect into the cache every ``(mode, n_episodes, seed, rule)`` of ``specs`` not there yet.

    Several processes of one machine may call this at once (parallel graders): they
    take turns on a lock file in the cache folder, so each set is collected once.
    Returns the cache files, in the order of ``specs``.
    """
    paths = [cache_path(*spec) for spec in specs]
    if all(path.exists() for path in paths):
        return paths
    os.makedirs(cache_dir(), exist_ok=True)
    with open(cache_dir() / ".collecting.lock", "a") as lock:
        try:
            import fcntl  # POSIX only; elsewhere two callers may both collect, and either file is right
        except ImportError:
            pass
        else:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        for spec, path in zip(specs, paths):
            if not path.exists():
                collect_demos(*spec, progress=progress)
    return paths


def collect_demos(
    mode: str = "hard",
    n_episodes: int = 100,
    seed: int = 0,
    rule: str | None = None,
    cache: bool = True,
    progress: bool = True,
) -> Demos:
    """Demonstrations of ``n_episodes`` expert episodes; see the module docstring.

    ``rule`` is the expert's ('random', 'upper' or 'lower'; left out, the setting's own:
    'random' on the courses, 'upper' in the tilt setting, whose only one it is).
    """
    rule = rule or default_rule(mode)
    make_expert(mode, seed, rule)  # a rule the setting has no expert for fails here, before any collecting
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")
    path = cache_path(mode, n_episodes, seed, rule)
    if cache and path.exists():
        try:
            with np.load(path) as data:
                return Demos(data["states"], data["actions"], data["episode"], mode, seed)
        except Exception as error:  # a damaged cache file is recollected, not trusted
            warnings.warn(f"ignoring unreadable demo cache {path.name} ({error}); collecting again")
    demos = _collect(mode, n_episodes, seed, rule, progress)
    if cache:
        _save_atomically(path, demos)
    return demos


def _collect(mode: str, n_episodes: int, seed: int, rule: str, progress: bool) -> Demos:
    from flappy.progress import progress_bar

    expert = make_expert(mode, seed, rule)
    states, actions, episode = [], [], []
    envs = [make_env(mode) for _ in range(n_episodes)]
    obs = [env.reset(seed=s)[0] for env, s in zip(envs, episode_seeds(seed, n_episodes, salt=DEMO_SALT))]
    live = list(range(n_episodes))
    # The episodes run side by side, so the bar counts the step they have all reached.
    expert_kind = "" if rule == default_rule(mode) else f" of the {rule}-gap expert"
    what = f"{n_episodes} {mode} demonstration{'' if n_episodes == 1 else 's'}{expert_kind}"
    with progress_bar(MAX_STEPS, f"collecting {what}", enabled=progress, finished=_episodes(n_episodes)) as bar:
        while live:
            chunks = expert.plan_batch([envs[i] for i in live])
            still = []
            for row, i in enumerate(live):
                states.append(obs[i])
                actions.append(chunks[row])
                episode.append(i)
                obs[i], _, terminated, truncated, _ = envs[i].advance(float(chunks[row, 0]))
                if not (terminated or truncated):
                    still.append(i)
            live = still
            bar.update(1)
            bar.set_postfix_str(f"{len(live)} of {_episodes(n_episodes)} flying", refresh=False)
    order = np.argsort(np.array(episode), kind="stable")
    return Demos(
        states=np.array(states, dtype=np.float32)[order],
        actions=np.array(actions, dtype=np.float32)[order],
        episode=np.array(episode, dtype=np.int64)[order],
        mode=mode,
        seed=seed,
    )


def _episodes(n: int) -> str:
    return f"{n} episode{'' if n == 1 else 's'}"


def _save_atomically(path: Path, demos: Demos) -> None:
    """Write to a temporary file beside ``path`` and rename it, so no reader sees half a file."""
    try:
        with atomic_open(path, "wb") as handle:
            np.savez(handle, states=demos.states, actions=demos.actions, episode=demos.episode)
    except OSError as error:  # a read-only cache still leaves the caller its demonstrations
        warnings.warn(f"could not cache demonstrations in {path.parent} ({error})")
