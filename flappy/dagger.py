"""DAgger's pieces that a student does not write: the learner's rollouts, recorded for the expert.

DAgger (Ross, Gordon and Bagnell, 2011) trains a policy on the states it reaches
itself: fly the current learner (at each query the expert takes over with probability
``beta``), ask the expert what it would have done at every state visited, add those
labels to all the data so far, train again.

The expert here is privileged: it plans from the course's layout and the bird's
position along it, which the four-number state does not hold. So a rollout records,
beside each state, what the expert needs to label it: the episode's layout key and the
bird's horizontal position (:class:`Visited`). ``expert.plan_at(layout, bird_x, states)``
then gives the expert's chunks there: the hard course's ``Expert`` needs only where the
bird is along the course, the tilt setting's ``BalancingExpert`` only the states (its
tilt and tilt rate), and the one call serves both.

``DaggerConfig`` holds a run's settings; :func:`collect_visited` is the rollout;
:func:`run_dagger` is the loop of the notebook and the command line, with the
iteration itself passed in (the student's ``dagger_iteration``).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np

from flappy.expert import Expert
from flappy.expert_tilt import BalancingExpert
from flappy.layout import Layout, episode_seeds, generate_layout
from flappy.physics import ACTION_CHUNK, EXECUTE_STEPS, MAX_STEPS
from flappy.settings import STATE_DIMS, check_expert, check_setting, layout_mode, make_env
from flappy.training import TrainConfig

DAGGER_SALT = 3  # the learner's DAgger courses are neither demonstration nor evaluation courses
FLIES_THE_COURSE = 950.0  # what P3's own check asks of DAgger's last learner on the student's run (mean length)


@dataclass
class Visited:
    """States a rollout reached, and what the expert needs to label them; N rows, one per step.

    ``states (N, 4)`` float32 (``(N, 6)`` in the tilt setting): the observations; ``chunks (N, 20)``
    float32: the chunk being flown at that step (the learner's, or the expert's where it had taken over);
    ``layout_keys (N,)`` int64 and ``bird_x (N,)`` float64: the course and the bird's
    position along it; ``episode (N,)`` int64; ``expert_in_control (N,)`` bool.
    """

    mode: str
    states: np.ndarray
    chunks: np.ndarray
    layout_keys: np.ndarray
    bird_x: np.ndarray
    episode: np.ndarray
    expert_in_control: np.ndarray

    def __post_init__(self):
        check_setting(self.mode)
        n = len(self.states)
        shapes = {"states": (n, STATE_DIMS[self.mode]), "chunks": (n, ACTION_CHUNK), "layout_keys": (n,),
                  "bird_x": (n,), "episode": (n,), "expert_in_control": (n,)}
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"Visited.{name} has shape {np.shape(getattr(self, name))}, expected {shape} "
                                 f"for {n} states")

    def __len__(self) -> int:
        return len(self.states)

    def layout(self, key) -> Layout:
        """The course of layout key ``key`` (one of ``layout_keys``)."""
        return _layout(layout_mode(self.mode), int(key))


@functools.lru_cache(maxsize=256)
def _layout(mode: str, key: int) -> Layout:
    return generate_layout(mode, key)


@dataclass(frozen=True)
class DaggerConfig:
    """One DAgger run: how many iterations, how many learner episodes each, the expert's share ``beta``.

    The expert flies a query with probability ``beta0 * beta_decay ** iteration`` (iteration 0 first).
    """

    iterations: int = 4
    episodes_per_iteration: int = 2
    beta0: float = 0.5
    beta_decay: float = 0.5
    mode: str = "hard"  # or "tilt", Problem 3's setting where errors compound
    seed: int = 0
    train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=1500, batch_size=256, lr=1e-3,
                                                                    warmup_steps=0, final_lr_fraction=1.0))

    def __post_init__(self):
        check_setting(self.mode)
        for name in ("iterations", "episodes_per_iteration"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"DaggerConfig.{name} must be a whole number, at least 1; got {value!r}")
        for name in ("beta0", "beta_decay"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"DaggerConfig.{name} must lie in [0, 1]; got {value!r}")

    def with_seed(self, seed: int) -> "DaggerConfig":
        """The same run with training seed ``seed``: its learners, its rollouts' courses and coins."""
        return dataclasses.replace(self, seed=int(seed), train=dataclasses.replace(self.train, seed=int(seed)))

    def rollout_seed(self, iteration: int) -> int:
        """The seed of iteration ``iteration``'s learner episodes: new courses every iteration."""
        return int(self.seed) * 1000 + int(iteration)


def collect_visited(policy, expert, mode: str = "hard", n_episodes: int = 2, beta: float = 0.0,
                    seed: int = 0, progress: bool = True) -> Visited:
    """Fly ``n_episodes`` episodes of ``policy`` (the expert takes a query with probability ``beta``).

    Every step is recorded with what the expert needs to label it (:class:`Visited`). The
    same ``seed`` gives the same courses and the same coin flips.
    """
    from flappy.progress import progress_bar
    from flappy.rollout import _torch_seeded, chunk_function

    _check_flight(mode, expert, beta, n_episodes)
    act = chunk_function(policy)
    coins = np.random.default_rng([DAGGER_SALT, int(seed)])
    envs = [make_env(mode) for _ in range(n_episodes)]
    obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, episode_seeds(seed, n_episodes, salt=DAGGER_SALT))])
    rows = {name: [] for name in ("states", "chunks", "layout_keys", "bird_x", "episode", "expert_in_control")}
    live = list(range(n_episodes))
    episodes = f"{n_episodes} episode{'' if n_episodes == 1 else 's'}"
    with progress_bar(MAX_STEPS, f"flying the learner on {mode} (beta = {beta:.2f})", enabled=progress,
                      finished=episodes) as bar, _torch_seeded(seed):
        while live:
            envs_live = [envs[i] for i in live]
            chunks = act(obs[live], envs_live)
            by_expert = coins.random(len(live)) < beta
            if by_expert.any():
                chunks = chunks.copy()
                chunks[by_expert] = expert.plan_batch([e for e, b in zip(envs_live, by_expert) if b])
            for k in range(EXECUTE_STEPS):
                still, keep = [], []
                for row, i in enumerate(live):
                    rows["states"].append(obs[i].copy())
                    rows["chunks"].append(chunks[row])
                    rows["layout_keys"].append(envs[i].layout.key)
                    rows["bird_x"].append(envs[i].bird_position[0])
                    rows["episode"].append(i)
                    rows["expert_in_control"].append(bool(by_expert[row]))
                    obs[i], _, terminated, truncated, _ = envs[i].advance(float(chunks[row, k]))
                    if not (terminated or truncated):
                        still.append(i)
                        keep.append(row)
                if len(still) < len(live):
                    chunks, by_expert, live = chunks[keep], by_expert[keep], still
                bar.update(1)
                bar.set_postfix_str(f"{len(live)} of {episodes} flying", refresh=False)
                if not live:
                    break
    return _visited(mode, rows)


def _check_flight(mode: str, expert, beta: float, n_episodes: int) -> None:
    check_expert(expert, mode)
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta is the expert's share of the queries and must lie in [0, 1]; got {beta!r}")
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")


def _visited(mode: str, rows: dict[str, list]) -> Visited:
    """The rows recorded step by step, as one :class:`Visited`, episode by episode."""
    order = np.argsort(np.array(rows["episode"]), kind="stable")
    return Visited(
        mode=mode,
        states=np.array(rows["states"], dtype=np.float32).reshape(-1, STATE_DIMS[mode])[order],
        chunks=np.array(rows["chunks"], dtype=np.float32).reshape(-1, ACTION_CHUNK)[order],
        layout_keys=np.array(rows["layout_keys"], dtype=np.int64)[order],
        bird_x=np.array(rows["bird_x"], dtype=np.float64)[order],
        episode=np.array(rows["episode"], dtype=np.int64)[order],
        expert_in_control=np.array(rows["expert_in_control"], dtype=bool)[order],
    )


@dataclass
class DaggerIteration:
    """What one iteration of :func:`run_dagger` measured: the data, the learner's flight, the time."""

    iteration: int
    labels: int  # rows of the aggregated data the learner of this iteration was trained on
    result: object  # EvalResult of that learner
    seconds: float


def run_dagger(iteration_fn, make_policy, loss_fn, states, actions, expert, config: DaggerConfig,
               evaluate_episodes: int = 50, eval_seed: int = 0, progress: bool = True):
    """DAgger from the data ``states (N, 4)``, ``actions (N, 20)``: train, evaluate, iterate; returns
    ``(policy, [DaggerIteration, ...])`` with one entry per trained learner (``config.iterations + 1``).

    ``iteration_fn(policy, states, actions, expert, iteration, config) -> (states, actions)`` is one
    DAgger iteration (the notebook's ``dagger_iteration``); ``make_policy()`` builds a fresh learner,
    trained from scratch on all the data each time with ``loss_fn``.
    """
    import time

    import torch

    from flappy.rollout import evaluate
    from flappy.training import train

    history = []
    policy = None
    for iteration in range(config.iterations + 1):
        if iteration:
            states, actions = iteration_fn(policy, states, actions, expert, iteration - 1, config)
            states, actions = np.asarray(states, dtype=np.float32), np.asarray(actions, dtype=np.float32)
        start = time.perf_counter()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.train.seed)
            policy = make_policy()
        train(policy, loss_fn, states, actions, config.train, progress=progress,
              desc=f"training the learner on {len(states)} labels")
        result = evaluate(policy, config.mode, n_episodes=evaluate_episodes, seed=eval_seed, progress=progress)
        history.append(DaggerIteration(iteration, len(states), result, time.perf_counter() - start))
    return policy, history


def as_many_pairs(history, demos, make_policy, loss_fn, config: DaggerConfig, evaluate_episodes: int = 50,
                  eval_seed: int = 0, progress: bool = True) -> dict:
    """BC beside DAgger: ``{labels: EvalResult}`` of a learner trained on as many of ``demos``' first pairs as
    each DAgger iteration of ``history`` had labels (the start is DAgger's own first learner, already BC)."""
    import torch

    from flappy.rollout import evaluate
    from flappy.training import train

    results = {history[0].labels: history[0].result}
    for step in history[1:]:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.train.seed)
            learner = make_policy()
        train(learner, loss_fn, *first_steps(demos, step.labels), config.train, progress=progress,
              desc=f"training BC on {step.labels} of the expert's pairs")
        results[step.labels] = evaluate(learner, config.mode, n_episodes=evaluate_episodes, seed=eval_seed,
                                        progress=progress)
    return results


def first_steps(demos, n_steps: int):
    """The first ``n_steps`` (state, chunk) pairs of ``demos``: ``(states (n, 4), actions (n, 20))``."""
    if not 1 <= n_steps <= len(demos):
        raise ValueError(f"n_steps must lie in [1, {len(demos)}], got {n_steps}")
    return demos.states[:n_steps], demos.actions[:n_steps]


def library_object(name: str, **fields):
    """Build the library's ``Expert``, ``BalancingExpert``, ``Visited`` or ``DaggerConfig`` from plain data
    (``train`` as a dict).

    Checks build the objects they give a student's functions this way, on the side where
    those functions run (:mod:`flappy.public_checks.dagger_label`).
    """
    if name == "Expert":
        return Expert(**fields)
    if name == "BalancingExpert":
        return BalancingExpert(**fields)
    if name == "Visited":
        return Visited(**fields)
    if name == "DaggerConfig":
        train = fields.pop("train", None)
        return DaggerConfig(**fields, **({"train": TrainConfig(**train)} if train is not None else {}))
    raise ValueError(f"no library object {name!r}: use Expert, BalancingExpert, Visited or DaggerConfig")
