"""Physics Flappy Bird, simulated with pymunk, behind the Gymnasium ``Env`` API.

A bird flies rightwards at constant speed through a course of pipes. Each step the
policy names a **target height**; a built-in PD controller turns it into vertical
thrust, limited to between zero and twice gravity, so the bird has momentum and
cannot change height instantly.

Observation: ``Box(0, 1, (4,), float32)``
    0. distance from the bird to the leading edge of the next pipe (1 = one pipe
       spacing or more; 0 while inside the pipe)
    1. centre height of gap 1 of that pipe (the upper gap of a double pipe)
    2. centre height of gap 2 (the lower gap; equal to gap 1 at a single pipe)
    3. height of the bird

Action: ``Box(0, 1, (1,), float32)``, the target height for this step. A value
outside [0, 1] or a NaN raises ``ValueError``; nothing is clipped silently.

Reward: 1 for every step survived.

Termination: the bird touches the floor, the ceiling, a pipe or the divider
between the two gaps of a double pipe. Truncation: after ``MAX_STEPS`` steps.

Modes: ``"easy"`` has single-gap pipes only; ``"hard"`` alternates single and
double-gap pipes. The midpoint of a double pipe's two gaps lies on its divider.

``info`` holds ``crash`` (None, 'floor', 'ceiling', 'pipe' or 'divider'),
``pipes_passed``, ``next_pipe`` (index into the layout), ``step`` and ``layout``
(the :class:`~flappy.layout.Layout` of the episode).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pymunk
from gymnasium import spaces

from flappy.layout import PIPE_SPACING, Layout, check_mode, generate_layout
from flappy.physics import (  # noqa: F401  (ACTION_CHUNK ... ENV_VERSION are re-exported: the env's public constants)
    ACTION_CHUNK,
    ACTION_TOLERANCE,
    BIRD_RADIUS,
    BIRD_X0,
    BIRD_Y0,
    DT,
    ENV_VERSION,
    EXECUTE_STEPS,
    GRAVITY,
    KD,
    KP,
    MAX_STEPS,
    MAX_THRUST,
    SPEED,
)

_BIRD, _FLOOR, _CEILING, _PIPE, _DIVIDER = 1, 2, 3, 4, 5
_CRASH_LABELS = {_FLOOR: "floor", _CEILING: "ceiling", _PIPE: "pipe", _DIVIDER: "divider"}


class FlappyEnv(gym.Env):
    """Flappy Bird with a PD-controlled bird (``gymnasium.make("flappy/FlappyHard-v2")``, or ``Easy``).

    Observation: ``Box(0, 1, (4,), float32)``: distance to the next pipe, the centre
    heights of its gap 1 and gap 2 (equal at a single pipe), the bird's height.
    Action: ``Box(0, 1, (1,), float32)``: this step's target height (outside [0, 1] or NaN
    raises ``ValueError``). Reward: 1 per step survived. Termination: floor, ceiling, a
    pipe or a divider; truncation after ``MAX_STEPS``. The module docstring says each in full.

    Version history:

    * v2: stronger gravity and a later commitment point, so that one chunk spent between
      the gaps of a double pipe is too late to reach either.
    * v1: the first version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, mode: str = "easy", render_mode: str | None = None):
        self.mode = check_mode(mode)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}: use None or 'rgb_array'")
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0.0, 1.0, shape=(4,), dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
        self.layout: Layout | None = None
        self._space: pymunk.Space | None = None
        self._done = True

    # -- episode -----------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``options={'layout_key': k}`` replays the course of key ``k``.

        Returns ``(obs (4,) float32, info)``.
        """
        super().reset(seed=seed)
        options = options or {}
        key = options.get("layout_key")
        if key is None:
            key = int(self.np_random.integers(2**63 - 1))
        self.layout = generate_layout(self.mode, int(key))
        self._rights = self.layout.rights
        self._build_space()
        self.steps = 0
        self.pipes_passed = 0
        self.crash: str | None = None
        self._done = False
        return self._observation(), self._info()

    def step(self, action):
        """Advance one step toward the target height ``action`` (a number in [0, 1])."""
        return self.advance(validate_target(action))

    def advance(self, target: float):
        """``step`` for a target already checked to be a float in [0, 1]."""
        if self._done:
            raise RuntimeError(
                "step() called after the episode ended (terminated or truncated): call reset() first"
            )
        body = self._bird
        y = body.position.y
        vy = body.velocity.y
        thrust = KP * (target - y) - KD * vy + GRAVITY
        thrust = min(max(thrust, 0.0), MAX_THRUST)
        body.velocity = (SPEED, vy)
        body.force = (0.0, thrust * body.mass)
        self._space.step(DT)
        self.steps += 1

        x = body.position.x
        while self.pipes_passed < len(self._rights) and self._rights[self.pipes_passed] + BIRD_RADIUS < x:
            self.pipes_passed += 1
        terminated = self.crash is not None
        truncated = not terminated and self.steps >= MAX_STEPS
        self._done = terminated or truncated
        return self._observation(), 1.0, terminated, truncated, self._info()

    # -- state -------------------------------------------------------------------

    @property
    def bird_position(self) -> tuple[float, float]:
        """``(x, y)`` of the bird's centre in course units."""
        p = self._bird.position
        return float(p.x), float(p.y)

    @property
    def done(self) -> bool:
        return self._done

    def next_pipe_index(self) -> int:
        return min(self.pipes_passed, len(self.layout.pipes) - 1)

    def _observation(self) -> np.ndarray:
        x, y = self._bird.position
        pipe = self.layout.pipes[self.next_pipe_index()]
        distance = min(max((pipe.left - x) / PIPE_SPACING, 0.0), 1.0)
        gap1 = pipe.gaps[0]
        gap2 = pipe.gaps[-1]
        return np.array([distance, gap1, gap2, min(max(y, 0.0), 1.0)], dtype=np.float32)

    def _info(self) -> dict:
        return {
            "crash": self.crash,
            "pipes_passed": self.pipes_passed,
            "next_pipe": self.next_pipe_index(),
            "step": self.steps,
            "layout": self.layout,
        }

    # -- physics -----------------------------------------------------------------

    def _build_space(self) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, -GRAVITY)
        bird = pymunk.Body(1.0, math.inf)
        bird.position = (BIRD_X0, BIRD_Y0)
        bird.velocity = (SPEED, 0.0)
        circle = pymunk.Circle(bird, BIRD_RADIUS)
        circle.collision_type = _BIRD
        space.add(bird, circle)

        end = self.layout.pipes[-1].right + 2.0
        static = space.static_body
        shapes = [
            _box(static, -1.0, end, -1.0, 0.0, _FLOOR),
            _box(static, -1.0, end, 1.0, 2.0, _CEILING),
        ]
        for pipe in self.layout.pipes:
            for label, bottom, top in pipe.blocks():
                kind = _DIVIDER if label == "divider" else _PIPE
                shapes.append(_box(static, pipe.left, pipe.right, bottom, top, kind))
        space.add(*shapes)

        for kind in _CRASH_LABELS:
            space.on_collision(_BIRD, kind, begin=self._on_crash)
        self._space = space
        self._bird = bird

    def _on_crash(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        if self.crash is None:
            other = arbiter.shapes[1] if arbiter.shapes[0].collision_type == _BIRD else arbiter.shapes[0]
            self.crash = _CRASH_LABELS[other.collision_type]
        arbiter.process_collision = False

    # -- rendering ---------------------------------------------------------------

    def render(self):
        """An RGB frame ``(H, W, 3)`` uint8 of the current state, or None without a render mode."""
        if self.render_mode is None:
            return None
        return self.render_frame()

    def render_frame(self, plan: np.ndarray | None = None) -> np.ndarray:
        """An RGB frame ``(H, W, 3)`` uint8; ``plan`` (k,) target heights are drawn ahead of the bird."""
        from flappy.render import draw_frame

        if self.layout is None:
            raise RuntimeError("render() before reset(): call reset() first")
        return draw_frame(self.layout, self.bird_position, plan=plan, crashed=self.crash is not None)


def _box(body: pymunk.Body, x0: float, x1: float, y0: float, y1: float, kind: int) -> pymunk.Poly:
    shape = pymunk.Poly(body, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    shape.collision_type = kind
    return shape


def validate_target(action, what: str = "target height") -> float:
    """One action from a number or a size-1 array; ValueError when NaN or outside [0, 1].

    ``what`` names the action in the error ("target height", or the tilt setting's "torque command").
    """
    value = np.asarray(action, dtype=np.float64)
    if value.size != 1:
        raise ValueError(
            f"the action is one {what}, got an array of shape {value.shape}: "
            "pass a number or an array of shape (1,)"
        )
    target = float(value.reshape(()))
    if not math.isfinite(target):
        raise ValueError(f"the {what} is {target}: the policy produced a NaN or infinity")
    if target < -ACTION_TOLERANCE or target > 1.0 + ACTION_TOLERANCE:
        raise ValueError(
            f"the {what} {target:.4g} is outside [0, 1]: clamp the action, e.g. x.clamp(0, 1)"
        )
    return min(max(target, 0.0), 1.0)


def make_env(mode: str = "easy", render_mode: str | None = None) -> FlappyEnv:
    """A new :class:`FlappyEnv`; ``mode`` is 'easy' or 'hard'."""
    return FlappyEnv(mode=mode, render_mode=render_mode)
