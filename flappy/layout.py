"""Pipe layouts: where the pipes stand and where their gaps are.

A layout is drawn once per episode from one integer key, so the same key always
gives the same course. It is plain data (frozen dataclasses) shared by the
environment, the expert and the renderer.

World units: the course is 1.0 tall (floor at y = 0, ceiling at y = 1); the bird
flies rightwards and pipes stand roughly ``PIPE_SPACING`` apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MODES = ("easy", "hard")

PIPE_WIDTH = 0.12
PIPE_SPACING = 1.0  # mean distance between the leading edges of two pipes
# Pipes stand a whole number of policy queries apart (a query every 10 steps = 0.1
# units), so the expert commits to a gap right where a policy is asked for a new chunk.
PIPE_SPACING_CHOICES = (0.9, 1.0, 1.1)
FIRST_PIPE_X = 1.0
N_PIPES = 14  # enough for MAX_STEPS steps plus the planning horizon

SINGLE_GAP_HEIGHT = 0.26
DOUBLE_GAP_HEIGHT = 0.18
DOUBLE_GAP_OFFSET = 0.21  # each gap's centre sits this far above / below the pipe's midpoint
DIVIDER_HALF_HEIGHT = DOUBLE_GAP_OFFSET - DOUBLE_GAP_HEIGHT / 2  # 0.12: the divider is 0.24 tall

EASY_CENTRE_RANGE = (0.25, 0.75)
EASY_MAX_CHANGE = 0.25
HARD_SINGLE_RANGE = (0.35, 0.65)
HARD_SINGLE_NEAR_MID = 0.10  # a single pipe after a double stays this close to the double's midpoint
HARD_DOUBLE_MID_RANGE = (0.33, 0.67)
HARD_DOUBLE_NEAR_PREV = 0.02  # a double pipe is centred this close to the previous single gap


@dataclass(frozen=True)
class Pipe:
    """One pipe: its horizontal extent and the centres of its one or two gaps.

    ``gaps`` is ``(upper, lower)`` for a double pipe and ``(centre,)`` for a single one.
    """

    left: float
    gaps: tuple[float, ...]

    @property
    def right(self) -> float:
        return self.left + PIPE_WIDTH

    @property
    def is_double(self) -> bool:
        return len(self.gaps) == 2

    @property
    def gap_height(self) -> float:
        return DOUBLE_GAP_HEIGHT if self.is_double else SINGLE_GAP_HEIGHT

    @property
    def midpoint(self) -> float:
        """Mean of the gap centres: for a double pipe, the middle of the divider."""
        return float(sum(self.gaps) / len(self.gaps))

    def blocks(self) -> list[tuple[str, float, float]]:
        """Solid vertical spans as ``(label, y_bottom, y_top)``; labels 'pipe' or 'divider'."""
        half = self.gap_height / 2
        if self.is_double:
            upper, lower = self.gaps
            return [
                ("pipe", 0.0, lower - half),
                ("divider", lower + half, upper - half),
                ("pipe", upper + half, 1.0),
            ]
        (centre,) = self.gaps
        return [("pipe", 0.0, centre - half), ("pipe", centre + half, 1.0)]


@dataclass(frozen=True)
class Layout:
    """The whole course of one episode: the mode, the key it was drawn from, the pipes."""

    mode: str
    key: int
    pipes: tuple[Pipe, ...]

    def __post_init__(self):
        check_mode(self.mode)

    @property
    def rights(self) -> np.ndarray:
        """Right edges of the pipes, shape ``(N_PIPES,)``, for ``np.searchsorted``."""
        return np.array([p.right for p in self.pipes])


def check_mode(mode: str) -> str:
    """Return ``mode`` if it is a known mode, else raise a ValueError that lists the known ones."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}: use one of {', '.join(map(repr, MODES))}")
    return mode


def generate_layout(mode: str, key: int) -> Layout:
    """Draw the pipes of one episode from the integer ``key`` (same key, same course).

    easy: single gaps only, each within ``EASY_MAX_CHANGE`` of the last.
    hard: single and double pipes alternate, starting with a single one. A double
    pipe is centred near the previous single gap, so the height at which the bird
    approaches it says nothing about which of its two gaps to take.
    """
    check_mode(mode)
    rng = np.random.default_rng(key)
    pipes = []
    left = FIRST_PIPE_X
    previous = 0.5
    for index in range(N_PIPES):
        if mode == "easy":
            lo, hi = EASY_CENTRE_RANGE
            centre = float(np.clip(previous + rng.uniform(-EASY_MAX_CHANGE, EASY_MAX_CHANGE), lo, hi))
            gaps = (centre,)
            previous = centre
        elif index % 2 == 0:
            lo, hi = HARD_SINGLE_RANGE
            near = HARD_SINGLE_NEAR_MID if index > 0 else (hi - lo) / 2
            centre = float(np.clip(previous + rng.uniform(-near, near), lo, hi))
            gaps = (centre,)
            previous = centre
        else:
            lo, hi = HARD_DOUBLE_MID_RANGE
            mid = float(np.clip(previous + rng.uniform(-HARD_DOUBLE_NEAR_PREV, HARD_DOUBLE_NEAR_PREV), lo, hi))
            gaps = (mid + DOUBLE_GAP_OFFSET, mid - DOUBLE_GAP_OFFSET)
            previous = mid
        pipes.append(Pipe(left=round(left, 6), gaps=tuple(round(g, 6) for g in gaps)))
        left += PIPE_SPACING_CHOICES[int(rng.integers(len(PIPE_SPACING_CHOICES)))]
    return Layout(mode=mode, key=int(key), pipes=tuple(pipes))


def episode_seeds(seed: int, n_episodes: int, salt: int) -> list[int]:
    """Reset seeds of ``n_episodes`` episodes; the same ``seed`` and ``salt`` give the same courses.

    ``salt`` keeps families of episodes apart (demonstrations, evaluation).
    """
    return [int(np.random.SeedSequence([salt, int(seed), i]).generate_state(1)[0]) for i in range(n_episodes)]
