"""Flappy Bird for imitation learning: environment, expert, demonstrations, rollouts."""

from flappy.env import ACTION_CHUNK, EXECUTE_STEPS, MAX_STEPS, FlappyEnv, make_env
from flappy.expert import Expert
from flappy.rollout import EvalResult, evaluate, record_rollout

try:  # gymnasium.make("flappy/FlappyHard-v1") for code that builds envs by id
    import gymnasium as _gym

    for _mode in ("easy", "hard"):
        _id = f"flappy/Flappy{_mode.capitalize()}-v1"
        if _id not in _gym.registry:
            _gym.register(_id, entry_point="flappy.env:FlappyEnv", kwargs={"mode": _mode})
except ImportError:  # pragma: no cover
    pass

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
