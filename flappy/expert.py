"""The expert: a planner that reads the environment's pipe layout directly.

For every pipe the expert picks one gap to fly through (a single pipe has only
one). It holds its height until the pipe is near, then glides to the chosen gap
along a smooth ramp of bounded slope. A chunk is that reference path sampled at
the bird's next ``ACTION_CHUNK`` positions.

* ``Expert(seed)`` picks the upper or the lower gap of each double pipe 50/50 and
  commits to it for that pipe: the demonstrations are **bimodal** at double pipes.
* ``Expert(seed, rule="upper")`` (or ``"lower"``) always picks the same gap: the
  deterministic expert for DAgger-style problems.

Its choices are drawn from ``(seed, layout key)`` alone, so they do not depend on
the order in which episodes are planned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flappy.env import FlappyEnv
from flappy.layout import Layout
from flappy.physics import ACTION_CHUNK, BIRD_RADIUS, BIRD_Y0, DT, SPEED

# The expert starts its move toward a double pipe's gap only when the pipe is this
# close (in course units; 0.01 per step): before that the state cannot tell which
# gap it will take. It is late on purpose: 20 steps leave just enough time to reach a
# gap, so a policy that spends its first chunk after the commitment between the two
# gaps (one chunk executes 10 steps) can no longer reach either of them.
DOUBLE_COMMIT_DISTANCE = 0.195
# ... and ends the ramp this far before the pipe, so the bird settles in the gap.
RAMP_END_DISTANCE = 0.12
COMMIT_JUMP = 0.5  # fraction of the way to the gap the target moves at once
SINGLE_START_MARGIN = 0.05  # a glide toward a single pipe starts this far past the previous pipe
RULES = ("random", "upper", "lower")
FEW_EPISODES = 6  # below this many episodes plan_batch plans each alone (measured: 1 to 2 episodes 2-4x faster)


@dataclass(frozen=True)
class _Plan:
    """Per-pipe ramps of one layout: arrays of shape (N_PIPES,)."""

    edges: np.ndarray  # x beyond which the pipe is cleared
    start: np.ndarray
    end: np.ndarray
    previous: np.ndarray
    target: np.ndarray
    double: np.ndarray


class Expert:
    """Privileged planner; ``plan(env) -> (20,)`` and ``plan_batch(envs) -> (B, 20)`` float32."""

    def __init__(self, seed: int = 0, rule: str = "random"):
        if rule not in RULES:
            raise ValueError(f"unknown expert rule {rule!r}: use one of {', '.join(map(repr, RULES))}")
        self.seed = int(seed)
        self.rule = rule
        self._plans: dict[int, _Plan] = {}
        self._offsets = SPEED * DT * np.arange(1, ACTION_CHUNK + 1)

    def __repr__(self) -> str:
        return f"Expert(seed={self.seed}, rule={self.rule!r})"

    def choices(self, layout: Layout) -> np.ndarray:
        """Index of the gap taken at each pipe, shape (N_PIPES,): 0 = gap 1 (upper), 1 = gap 2."""
        if self.rule == "upper":
            coins = np.zeros(len(layout.pipes), dtype=np.int64)
        elif self.rule == "lower":
            coins = np.ones(len(layout.pipes), dtype=np.int64)
        else:
            coins = np.random.default_rng([self.seed, layout.key]).integers(0, 2, len(layout.pipes))
        return np.array([c if p.is_double else 0 for c, p in zip(coins, layout.pipes)])

    def _plan_for(self, layout: Layout) -> _Plan:
        plan = self._plans.get(layout.key)
        if plan is not None:
            return plan
        if len(self._plans) > 4096:
            self._plans.clear()
        choices = self.choices(layout)
        target = np.array([p.gaps[c] for p, c in zip(layout.pipes, choices)])
        previous = np.concatenate([[BIRD_Y0], target[:-1]])
        lefts = np.array([p.left for p in layout.pipes])
        edges = np.array([p.right for p in layout.pipes]) + BIRD_RADIUS
        cleared = np.concatenate([[0.0], edges[:-1]])
        double = np.array([p.is_double for p in layout.pipes])
        # Single pipes: glide from just after the previous pipe is cleared.
        start = np.where(double, lefts - DOUBLE_COMMIT_DISTANCE, cleared + SINGLE_START_MARGIN)
        end = lefts - RAMP_END_DISTANCE
        plan = _Plan(edges=edges, start=start, end=end, previous=previous, target=target, double=double)
        self._plans[layout.key] = plan
        return plan

    def reference(self, layout: Layout, xs: np.ndarray) -> np.ndarray:
        """Target heights the expert wants at bird positions ``xs`` (k,) -> (k,)."""
        plan = self._plan_for(layout)
        j = np.minimum(np.searchsorted(plan.edges, xs), len(plan.edges) - 1)
        return _heights(xs, plan.start[j], plan.end[j], plan.double[j], plan.previous[j], plan.target[j])

    def plan(self, env: FlappyEnv) -> np.ndarray:
        """The next ``ACTION_CHUNK`` target heights for ``env``, shape (20,) float32."""
        env = env.unwrapped
        if env.layout is None:
            raise RuntimeError("the expert plans for a running episode: call env.reset() first")
        x, _ = env.bird_position
        return self.reference(env.layout, x + self._offsets).astype(np.float32)

    def plan_at(self, layout: Layout, bird_x, states=None) -> np.ndarray:
        """Chunks for a bird at horizontal positions ``bird_x (k,)`` of ``layout``, shape (k, 20) float32.

        The same chunks ``plan`` gives there: the expert's plan depends on where along the
        course the bird is, not on its height, so it can label any state a learner reaches.
        ``states (k, 4)``, the visited states, are taken and not needed (the tilt setting's
        expert needs them), so one call serves both experts.
        """
        if states is not None and len(states) != len(np.atleast_1d(bird_x)):
            raise ValueError(f"{len(states)} states for {len(np.atleast_1d(bird_x))} positions bird_x")
        xs = np.asarray(bird_x, dtype=np.float64).reshape(-1, 1) + self._offsets
        return self.reference(layout, xs.ravel()).reshape(xs.shape).astype(np.float32)

    def plan_batch(self, envs) -> np.ndarray:
        """Chunks for several environments, shape (B, 20) float32: row ``b`` is ``plan(envs[b])``, bit for bit."""
        if not envs:
            return np.zeros((0, ACTION_CHUNK), np.float32)
        # A few episodes (DAgger's mixed rollouts) plan faster one by one than through the stacking below.
        if len(envs) < FEW_EPISODES:
            return np.stack([self.plan(env) for env in envs])
        envs = [env.unwrapped for env in envs]
        if any(env.layout is None for env in envs):
            raise RuntimeError("the expert plans for a running episode: call env.reset() first")
        plans = [self._plan_for(env.layout) for env in envs]
        if len({len(plan.edges) for plan in plans}) != 1:
            return np.stack([self.plan(env) for env in envs])
        # One array operation for all the episodes instead of one call each: demonstrations plan every step
        # of every episode. The same elementwise arithmetic as ``reference``, so the same float64 values.
        xs = np.array([env.bird_position[0] for env in envs])[:, None] + self._offsets  # (B, 20)
        edges = np.stack([plan.edges for plan in plans])  # (B, N_PIPES)
        # searchsorted(edges, x) on sorted edges: how many edges lie below x.
        j = np.minimum((edges[:, None, :] < xs[:, :, None]).sum(axis=2), edges.shape[1] - 1)  # (B, 20)

        def at(field: str) -> np.ndarray:
            return np.take_along_axis(np.stack([getattr(plan, field) for plan in plans]), j, axis=1)

        return _heights(xs, at("start"), at("end"), at("double"), at("previous"), at("target")).astype(np.float32)


def _heights(xs, start, end, double, previous, target) -> np.ndarray:
    """The reference height at positions ``xs`` whose pipe's ramp is ``start``...``target`` (arrays of xs's shape)."""
    f = np.clip((xs - start) / (end - start), 0.0, 1.0)
    # At a double pipe the target jumps part of the way at the commitment, then
    # eases into the gap: the bird leaves at full thrust, so a few steps later its
    # height shows the choice. Toward a single pipe it glides smoothly, because
    # inside a pipe the state does not say how soon the bird will leave it.
    committed = np.where(f > 0.0, COMMIT_JUMP + (1.0 - COMMIT_JUMP) * f * (2.0 - f), 0.0)
    gliding = f * f * (3.0 - 2.0 * f)
    eased = np.where(double, committed, gliding)
    return previous + eased * (target - previous)
