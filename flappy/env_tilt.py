"""The tilting bird: Problem 3's setting, where a learner's small errors compound.

The bird flies the hard course as in :class:`~flappy.env.FlappyEnv`, but its height is
flown for it: its PD controller follows the upper-gap expert's path. What the policy
controls is the bird's **tilt**, and level is unstable: left alone, a small tilt grows
(``TILT_INSTABILITY · sin(tilt)``), and climbing pitches the bird back. Each step the
policy names a torque command; a chunk is 20 of them.

Observation: ``Box(0, 1, (6,), float32)``
    0-3. as FlappyEnv's: distance to the next pipe, its gap 1 and gap 2, the bird's height
    4. tilt, ``0.5 + tilt / (2 TILT_LIMIT)``: 0.5 is level, 0 and 1 the limits
    5. tilt rate, ``0.5 + rate / (2 TILT_RATE_SCALE)``, clipped to [0, 1]

Action: ``Box(0, 1, (1,), float32)``, a torque command: 0.5 is none; 0 and 1 turn the
bird at ``TILT_TORQUE`` rad/s² one way or the other. Outside [0, 1] or NaN raises
``ValueError``.

Reward: 1 for every step survived.

Termination: the tilt passes ``TILT_LIMIT`` (``info['crash'] == 'tilt'``), or any of
FlappyEnv's crashes. Truncation: after ``MAX_STEPS`` steps.

Each episode starts tilted by up to ``TILT_START_SPREAD``, drawn from its seed.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from flappy.env import FlappyEnv, validate_target
from flappy.expert import Expert
from flappy.physics import (
    DT,
    GRAVITY,
    KD,
    KP,
    MAX_THRUST,
    SPEED,
    TILT_CLIMB_COUPLING,
    TILT_ENV_VERSION,
    TILT_INSTABILITY,
    TILT_LIMIT,
    TILT_RATE_SCALE,
    TILT_START_SPREAD,
    TILT_TORQUE,
)

TILT_COLUMNS = (4, 5)  # where the tilt and its rate sit in the observation


def tilt_from_states(states) -> tuple[np.ndarray, np.ndarray]:
    """The tilt and tilt rate (radians, rad/s) that observations ``(B, 6)`` hold: two arrays ``(B,)``."""
    states = np.asarray(states, dtype=np.float64)
    tilt, rate = (states[:, column] for column in TILT_COLUMNS)
    return (tilt - 0.5) * 2.0 * TILT_LIMIT, (rate - 0.5) * 2.0 * TILT_RATE_SCALE


def tilt_acceleration(tilt, torque_action):
    """The tilt's acceleration (rad/s²) from the tilt (radians) and a torque command in [0, 1], without climbing."""
    return TILT_INSTABILITY * np.sin(tilt) + TILT_TORQUE * (2.0 * np.asarray(torque_action) - 1.0)


class FlappyTiltEnv(FlappyEnv):
    """The hard course with a bird that must keep its balance (``gymnasium.make("flappy/FlappyTilt-v1")``).

    Observation: ``Box(0, 1, (6,), float32)``: FlappyEnv's four numbers, then the tilt and its rate.
    Action: ``Box(0, 1, (1,), float32)``: a torque command, 0.5 none. Reward: 1 per step survived.
    Termination: the tilt past ``TILT_LIMIT``, or a crash of FlappyEnv's; truncation after
    ``MAX_STEPS``. The height follows the upper-gap expert's path. The module docstring says each in full.

    Version history:

    * v1: the first version (on FlappyEnv v2's course and physics).
    """

    version = TILT_ENV_VERSION

    def __init__(self, render_mode: str | None = None):
        super().__init__(mode="hard", render_mode=render_mode)
        self.setting = "tilt"
        self.observation_space = spaces.Box(0.0, 1.0, shape=(6,), dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
        self._pilot = Expert(0, rule="upper")
        self.tilt = 0.0
        self.tilt_rate = 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode (as FlappyEnv's ``reset``), tilted by up to ``TILT_START_SPREAD``.

        Returns ``(obs (6,) float32, info)``.
        """
        _, info = super().reset(seed=seed, options=options)
        self.tilt = float(self.np_random.uniform(-TILT_START_SPREAD, TILT_START_SPREAD))
        self.tilt_rate = 0.0
        return self._observation(), info

    def step(self, action):
        """Advance one step with the torque command ``action`` (a number in [0, 1])."""
        return self.advance(validate_torque(action))

    def advance(self, torque: float):
        """``step`` for a torque command already checked to be a float in [0, 1]."""
        x, y = self.bird_position
        target = float(self._pilot.reference(self.layout, np.array([x + SPEED * DT]))[0])
        thrust = min(max(KP * (target - y) - KD * self._bird.velocity.y + GRAVITY, 0.0), MAX_THRUST)
        climbing = thrust - GRAVITY
        self.tilt_rate += DT * (float(tilt_acceleration(self.tilt, torque)) - TILT_CLIMB_COUPLING * climbing)
        self.tilt += DT * self.tilt_rate
        _, reward, terminated, truncated, info = super().advance(target)
        if abs(self.tilt) > TILT_LIMIT and self.crash is None:
            self.crash = "tilt"
            terminated, truncated, self._done = True, False, True
            info = self._info()
        return self._observation(), reward, terminated, truncated, info

    def _observation(self) -> np.ndarray:
        tilt = min(max(0.5 + self.tilt / (2.0 * TILT_LIMIT), 0.0), 1.0)
        rate = min(max(0.5 + self.tilt_rate / (2.0 * TILT_RATE_SCALE), 0.0), 1.0)
        return np.concatenate([super()._observation(), np.array([tilt, rate], dtype=np.float32)])

    def render_frame(self, plan: np.ndarray | None = None) -> np.ndarray:
        """An RGB frame ``(H, W, 3)`` uint8; the chunk (torques) is not drawn, the tilt is."""
        from flappy.render import draw_frame

        if self.layout is None:
            raise RuntimeError("render() before reset(): call reset() first")
        return draw_frame(self.layout, self.bird_position, crashed=self.crash is not None, tilt=self.tilt)


def validate_torque(action) -> float:
    """One torque command from a number or a size-1 array; ValueError when NaN or outside [0, 1]."""
    return validate_target(action, what="torque command")
