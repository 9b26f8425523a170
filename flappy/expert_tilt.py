"""The balancing expert of the tilt setting: a feedback law on the tilt, planned a chunk ahead.

At a state of tilt ``a`` and tilt rate ``w`` it wants the turning acceleration that
cancels the tilt's own pull and brings it back to level like a critically damped spring,
``-TILT_INSTABILITY sin a - TILT_EXPERT_KP a - TILT_EXPERT_KD w``. A chunk is that law
rolled forward 20 steps on the tilt's model (climbing left out: the next chunk corrects
it), each command clipped to [0, 1].

Its chunk depends on the tilt and the tilt rate, which the observation holds: unlike the
hard course's expert it needs the **states** to label a learner's visits
(``plan_at(layout, bird_x, states)``). The bird's height is not its job: the environment
flies the upper-gap expert's path (``rule`` is that expert's).
"""

from __future__ import annotations

import numpy as np

from flappy.env_tilt import FlappyTiltEnv, tilt_acceleration, tilt_from_states
from flappy.layout import Layout
from flappy.physics import (
    ACTION_CHUNK,
    DT,
    TILT_EXPERT_KD,
    TILT_EXPERT_KP,
    TILT_INSTABILITY,
    TILT_TORQUE,
)


def balancing_chunks(tilt, rate) -> np.ndarray:
    """Torque commands that level tilts ``(B,)`` radians turning at ``rate (B,)`` rad/s: ``(B, 20)`` float32."""
    tilt = np.array(tilt, dtype=np.float64).reshape(-1)
    rate = np.array(rate, dtype=np.float64).reshape(-1)
    chunks = np.empty((len(tilt), ACTION_CHUNK), dtype=np.float32)
    for k in range(ACTION_CHUNK):
        wanted = -TILT_INSTABILITY * np.sin(tilt) - TILT_EXPERT_KP * tilt - TILT_EXPERT_KD * rate
        command = np.clip(0.5 + wanted / (2.0 * TILT_TORQUE), 0.0, 1.0)
        chunks[:, k] = command
        rate = rate + DT * tilt_acceleration(tilt, command)
        tilt = tilt + DT * rate
    return chunks


class BalancingExpert:
    """The tilt setting's expert; ``plan(env) -> (20,)``, ``plan_batch(envs) -> (B, 20)``,
    ``plan_at(layout, bird_x, states) -> (k, 20)`` float32 torque commands."""

    rule = "upper"  # the path the environment flies the bird's height along

    def __init__(self, seed: int = 0):
        self.seed = int(seed)

    def __repr__(self) -> str:
        return f"BalancingExpert(seed={self.seed})"

    def plan(self, env: FlappyTiltEnv) -> np.ndarray:
        """The next ``ACTION_CHUNK`` torque commands for ``env``, shape (20,) float32."""
        return self.plan_batch([env])[0]

    def plan_batch(self, envs) -> np.ndarray:
        """Chunks for several tilt environments, shape (B, 20) float32."""
        envs = [env.unwrapped for env in envs]
        for env in envs:
            if not isinstance(env, FlappyTiltEnv):
                raise TypeError(f"the balancing expert plans for the tilt setting's FlappyTiltEnv, "
                                f"got {type(env).__name__}: use Expert on the easy and hard courses")
            if env.layout is None:
                raise RuntimeError("the expert plans for a running episode: call env.reset() first")
        if not envs:
            return np.zeros((0, ACTION_CHUNK), np.float32)
        # From the observation, as plan_at does: a demonstration's label and a learner's are one function.
        return self.plan_at(None, None, np.stack([env._observation() for env in envs]))

    def plan_at(self, layout: Layout | None, bird_x, states=None) -> np.ndarray:
        """Chunks at the visited ``states (k, 6)`` (``layout`` and ``bird_x (k,)`` are not needed), (k, 20) float32.

        The same chunks ``plan`` gives at those states: they depend on the tilt and its rate only.
        """
        if states is None:
            raise TypeError("the balancing expert's plan depends on the tilt, which only the states hold: "
                            "call expert.plan_at(layout, bird_x, states) with the visited states (k, 6)")
        states = np.asarray(states, dtype=np.float32)
        if states.ndim != 2 or states.shape[1] != 6:
            raise ValueError(f"the tilt setting's states have shape (k, 6), got {states.shape}")
        if bird_x is not None and len(np.atleast_1d(bird_x)) != len(states):
            raise ValueError(f"bird_x has {len(np.atleast_1d(bird_x))} positions for {len(states)} states")
        return balancing_chunks(*tilt_from_states(states))
