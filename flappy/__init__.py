"""Flappy Bird for imitation learning: environment, expert, demonstrations, rollouts."""

import gymnasium as gym

from flappy.env import ACTION_CHUNK, ENV_VERSION, EXECUTE_STEPS, MAX_STEPS, FlappyEnv
from flappy.env_tilt import FlappyTiltEnv
from flappy.expert import Expert
from flappy.expert_tilt import BalancingExpert
from flappy.physics import TILT_ENV_VERSION
from flappy.rollout import EvalResult, evaluate, record_rollout
from flappy.settings import make_env

# gymnasium.make("flappy/FlappyHard-v2") for code that builds environments by id (the version: FlappyEnv's history)
for _mode in ("easy", "hard"):
    _id = f"flappy/Flappy{_mode.capitalize()}-v{ENV_VERSION}"
    if _id not in gym.registry:
        gym.register(_id, entry_point="flappy.env:FlappyEnv", kwargs={"mode": _mode})
# Problem 3's tilt setting has a version of its own (FlappyTiltEnv's history)
if f"flappy/FlappyTilt-v{TILT_ENV_VERSION}" not in gym.registry:
    gym.register(f"flappy/FlappyTilt-v{TILT_ENV_VERSION}", entry_point="flappy.env_tilt:FlappyTiltEnv")

__all__ = [
    "ACTION_CHUNK",
    "ENV_VERSION",
    "EXECUTE_STEPS",
    "MAX_STEPS",
    "BalancingExpert",
    "EvalResult",
    "Expert",
    "FlappyEnv",
    "FlappyTiltEnv",
    "evaluate",
    "make_env",
    "record_rollout",
]
