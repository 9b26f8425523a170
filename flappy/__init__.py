"""Flappy Bird for imitation learning: environment, expert, demonstrations, rollouts."""

import gymnasium as gym

from flappy.env import ACTION_CHUNK, EXECUTE_STEPS, MAX_STEPS, FlappyEnv, make_env
from flappy.expert import Expert
from flappy.rollout import EvalResult, evaluate, record_rollout

# gymnasium.make("flappy/FlappyHard-v1") for code that builds environments by id
for _mode in ("easy", "hard"):
    _id = f"flappy/Flappy{_mode.capitalize()}-v1"
    if _id not in gym.registry:
        gym.register(_id, entry_point="flappy.env:FlappyEnv", kwargs={"mode": _mode})

__all__ = [
    "ACTION_CHUNK",
    "EXECUTE_STEPS",
    "MAX_STEPS",
    "EvalResult",
    "Expert",
    "FlappyEnv",
    "evaluate",
    "make_env",
    "record_rollout",
]
