"""The settings a policy flies in, by name: the easy and hard courses of Problems 1-3, and Problem 3's tilt.

``make_env(setting)`` builds the environment of a setting; the rollouts, demonstrations and
DAgger take a setting's name wherever they take a mode.
"""

from __future__ import annotations

from flappy.env import FlappyEnv
from flappy.env_tilt import FlappyTiltEnv
from flappy.expert import Expert
from flappy.expert_tilt import BalancingExpert
from flappy.layout import MODES

SETTINGS = (*MODES, "tilt")
STATE_DIMS = {"easy": 4, "hard": 4, "tilt": 6}  # the observation's length in each setting
EXPERTS = (Expert, BalancingExpert)


def check_setting(setting: str) -> str:
    """Return ``setting`` if it is known, else raise a ValueError that lists the known ones."""
    if setting not in SETTINGS:
        raise ValueError(f"unknown mode {setting!r}: use one of {', '.join(map(repr, SETTINGS))}")
    return setting


def layout_mode(setting: str) -> str:
    """The course a setting flies: 'easy' or 'hard' (the tilt setting flies the hard course)."""
    return "hard" if check_setting(setting) == "tilt" else setting


def make_env(setting: str = "easy", render_mode: str | None = None) -> FlappyEnv:
    """A new environment of ``setting``: a :class:`FlappyEnv`, or a :class:`FlappyTiltEnv` for 'tilt'."""
    if check_setting(setting) == "tilt":
        return FlappyTiltEnv(render_mode=render_mode)
    return FlappyEnv(mode=setting, render_mode=render_mode)


def default_rule(setting: str) -> str:
    """The expert rule whose demonstrations a setting collects unless told: the tilt setting's height
    follows the upper-gap path, the courses' experts pick either gap."""
    return "upper" if check_setting(setting) == "tilt" else "random"


def make_expert(setting: str, seed: int = 0, rule: str | None = None):
    """The expert that demonstrates ``setting``: an :class:`Expert`, or the tilt's :class:`BalancingExpert`."""
    rule = rule or default_rule(setting)
    if setting == "tilt":
        if rule != BalancingExpert.rule:
            raise ValueError(f"the tilt setting's height follows the upper-gap path, so its expert's rule is "
                             f"'upper', not {rule!r}: leave rule out")
        return BalancingExpert(seed)
    return Expert(seed, rule=rule)


def check_expert(expert, setting: str) -> None:
    """A TypeError unless ``expert`` is the library's expert of ``setting``."""
    if not isinstance(expert, EXPERTS):
        raise TypeError(f"expert must be a flappy Expert or BalancingExpert, got {type(expert).__name__}")
    wanted = BalancingExpert if check_setting(setting) == "tilt" else Expert
    if not isinstance(expert, wanted):
        raise TypeError(f"the {setting} setting's expert is a {wanted.__name__}, got {expert!r}")
