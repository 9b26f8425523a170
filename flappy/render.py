"""Pictures of the course: RGB frames drawn with numpy, and notebook animations.

Frames need no window, display or ffmpeg: they are plain ``(H, W, 3)`` uint8 arrays.
Animations use matplotlib's JavaScript player (``to_jshtml``), which embeds the
frames in the notebook's HTML output.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from flappy.layout import Layout
from flappy.physics import BIRD_RADIUS, DT, SPEED

SCALE = 128  # pixels per course unit
HEIGHT = SCALE
WIDTH = 200
VIEW_BEHIND = 0.3  # course units shown behind the bird

SKY = (120, 198, 220)
PIPE = (84, 160, 62)
DIVIDER = (40, 110, 40)
GROUND = (222, 205, 140)
BIRD = (250, 200, 40)
CRASHED = (220, 50, 40)
PLAN = (200, 30, 120)


def _row(y: float) -> int:
    return int(round((1.0 - y) * SCALE))


def draw_frame(
    layout: Layout,
    bird: tuple[float, float],
    plan: np.ndarray | None = None,
    crashed: bool = False,
) -> np.ndarray:
    """Draw one frame ``(HEIGHT, WIDTH, 3)`` uint8 with the camera following the bird.

    ``plan`` is a chunk of target heights ``(k,)``; step ``i`` of it is drawn where the
    bird will be after ``i`` steps, so the picture shows where the policy means to fly.
    """
    bx, by = bird
    x0 = bx - VIEW_BEHIND
    frame = np.empty((HEIGHT, WIDTH, 3), dtype=np.uint8)
    frame[:] = SKY
    frame[-2:] = GROUND
    for pipe in layout.pipes:
        c0 = int(round((pipe.left - x0) * SCALE))
        c1 = int(round((pipe.right - x0) * SCALE))
        if c1 < 0 or c0 >= WIDTH:
            continue
        c0, c1 = max(c0, 0), min(c1, WIDTH)
        for label, bottom, top in pipe.blocks():
            r0, r1 = max(_row(top), 0), min(_row(bottom), HEIGHT)
            frame[r0:r1, c0:c1] = DIVIDER if label == "divider" else PIPE
    if plan is not None:
        step_px = SPEED * DT * SCALE
        centre_col = VIEW_BEHIND * SCALE
        for i, target in enumerate(np.asarray(plan, dtype=np.float64).reshape(-1)):
            col = int(round(centre_col + i * step_px))
            row = _row(float(target))
            if 0 <= col < WIDTH - 1 and 0 <= row < HEIGHT - 1:
                frame[row : row + 2, col : col + 2] = PLAN
    _disc(frame, VIEW_BEHIND * SCALE, (1.0 - by) * SCALE, BIRD_RADIUS * SCALE, CRASHED if crashed else BIRD)
    return frame


def _disc(frame: np.ndarray, col: float, row: float, radius: float, colour) -> None:
    r0, r1 = int(max(row - radius - 1, 0)), int(min(row + radius + 2, frame.shape[0]))
    c0, c1 = int(max(col - radius - 1, 0)), int(min(col + radius + 2, frame.shape[1]))
    if r0 >= r1 or c0 >= c1:
        return
    rr, cc = np.mgrid[r0:r1, c0:c1]
    inside = (rr + 0.5 - row) ** 2 + (cc + 0.5 - col) ** 2 <= radius**2
    frame[r0:r1, c0:c1][inside] = colour


ANIMATION_WIDTH = 600  # pixels: frames are scaled up by a whole factor to about this width
TITLE_HEIGHT = 36  # pixels above the frames for the title


def animate(frames: Sequence[np.ndarray], fps: int = 30, every: int = 2, title: str | None = None,
            width: int = ANIMATION_WIDTH):
    """A notebook animation (``IPython.display.HTML``) of ``frames`` ``(H, W, 3)``, showing every ``every``-th one.

    Each frame is scaled up by a whole factor to about ``width`` pixels (crisp pixels, no
    blur); ``title`` is written in a band above the frames, inside the figure, so it is
    never clipped (long titles wrap onto two lines).
    """
    import textwrap

    import matplotlib.pyplot as plt
    from IPython.display import HTML
    from matplotlib import animation

    shown = list(frames)[::every]
    if not shown:
        raise ValueError("animate() got no frames: record a rollout first")
    rows, cols = shown[0].shape[:2]
    scale = max(1, round(width / cols))
    lines = textwrap.wrap(title, width=max(20, scale * cols // 8)) if title else []
    band = TITLE_HEIGHT * (len(lines) > 0) + 16 * max(len(lines) - 1, 0)
    dpi = 100
    fig = plt.figure(figsize=(scale * cols / dpi, (scale * rows + band) / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, scale * rows / (scale * rows + band)))
    ax.set_axis_off()
    if lines:
        fig.text(0.5, 1 - band / 2 / (scale * rows + band), "\n".join(lines), ha="center", va="center",
                 fontsize=11)
    image = ax.imshow(shown[0], interpolation="nearest", aspect="auto")

    def update(i):
        image.set_data(shown[i])
        return (image,)

    anim = animation.FuncAnimation(fig, update, frames=len(shown), interval=1000 * every / fps, blit=True)
    html = anim.to_jshtml(default_mode="once")
    plt.close(fig)
    return HTML(html)
