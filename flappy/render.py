"""Pictures of the course: RGB frames drawn with numpy, and notebook animations.

Frames need no window, display or ffmpeg: they are plain ``(H, W, 3)`` uint8 arrays.
Animations are a small HTML and JavaScript player with the frames embedded as indexed
PNGs: nothing is fetched from the network, and a rollout of a few hundred steps adds
tens of kilobytes to a saved notebook.
"""

from __future__ import annotations

import base64
import hashlib
import html
import struct
import zlib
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
WING = (60, 40, 20)


def _row(y: float) -> int:
    return int(round((1.0 - y) * SCALE))


def draw_frame(
    layout: Layout,
    bird: tuple[float, float],
    plan: np.ndarray | None = None,
    crashed: bool = False,
    tilt: float | None = None,
) -> np.ndarray:
    """Draw one frame ``(HEIGHT, WIDTH, 3)`` uint8 with the camera following the bird.

    ``plan`` is a chunk of target heights ``(k,)``; step ``i`` of it is drawn where the
    bird will be after ``i`` steps, so the picture shows where the policy means to fly.
    ``tilt`` (radians, the tilt setting's) is drawn as a wing through the bird.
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
    if tilt is not None:
        _wing(frame, VIEW_BEHIND * SCALE, (1.0 - by) * SCALE, 2.0 * BIRD_RADIUS * SCALE, float(tilt))
    return frame


def _wing(frame: np.ndarray, col: float, row: float, half_length: float, tilt: float) -> None:
    for s in np.linspace(-half_length, half_length, int(4 * half_length) + 1):
        r, c = int(round(row - s * np.sin(tilt))), int(round(col + s * np.cos(tilt)))
        if 0 <= r < frame.shape[0] and 0 <= c < frame.shape[1]:
            frame[r, c] = WING


def _disc(frame: np.ndarray, col: float, row: float, radius: float, colour) -> None:
    r0, r1 = int(max(row - radius - 1, 0)), int(min(row + radius + 2, frame.shape[0]))
    c0, c1 = int(max(col - radius - 1, 0)), int(min(col + radius + 2, frame.shape[1]))
    if r0 >= r1 or c0 >= c1:
        return
    rr, cc = np.mgrid[r0:r1, c0:c1]
    inside = (rr + 0.5 - row) ** 2 + (cc + 0.5 - col) ** 2 <= radius**2
    frame[r0:r1, c0:c1][inside] = colour


ANIMATION_WIDTH = 600  # pixels: frames are shown scaled up by a whole factor to about this width


def png_bytes(frame: np.ndarray) -> bytes:
    """An indexed-colour PNG of ``frame`` ``(H, W, 3)`` uint8 with at most 256 colours.

    The course's frames hold a handful of flat colours, so one byte a pixel and deflate
    make a frame of a few hundred bytes (an RGB PNG of the same frame is several times larger).
    """
    frame = np.asarray(frame, dtype=np.uint8)
    rows, cols = frame.shape[:2]
    packed = frame.reshape(-1, 3).astype(np.uint32) @ np.array([1 << 16, 1 << 8, 1], dtype=np.uint32)
    keys, index = np.unique(packed, return_inverse=True)
    colours = np.stack([keys >> 16, (keys >> 8) & 0xFF, keys & 0xFF], axis=1)
    if len(colours) > 256:
        raise ValueError(f"a frame has {len(colours)} colours; an indexed PNG holds at most 256")
    scanlines = np.hstack([np.zeros((rows, 1), np.uint8), index.reshape(rows, cols).astype(np.uint8)])

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", cols, rows, 8, 3, 0, 0, 0)  # 8-bit palette indices
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"PLTE", colours.astype(np.uint8).tobytes())
            + chunk(b"IDAT", zlib.compress(scanlines.tobytes(), 9)) + chunk(b"IEND", b""))


# The player: plain JavaScript on the frames embedded above it, nothing fetched from the network
# (matplotlib's player loads an icon font from a CDN). Without JavaScript, e.g. in a notebook
# that is not trusted, the first frame shows and the controls stay hidden.
_PLAYER = """<div id="{id}" style="display:inline-block;font-family:sans-serif;font-size:13px">
{title}<img src="data:image/png;base64,{first}" width="{width}" height="{height}" alt="{alt}"
 style="display:block;image-rendering:crisp-edges;image-rendering:pixelated">
<div data-controls style="display:none;align-items:center;gap:4px;margin-top:4px;width:{width}px">
<button type="button" data-go="first" title="first frame">&#x23EE;&#xFE0E;</button>
<button type="button" data-go="back" title="one frame back">&#x25C0;&#xFE0E;</button>
<button type="button" data-go="play" title="play / pause" style="min-width:3em">&#x25B6;&#xFE0E;</button>
<button type="button" data-go="next" title="one frame on">&#x25B6;&#xFE0E;|</button>
<button type="button" data-go="last" title="last frame">&#x23ED;&#xFE0E;</button>
<input type="range" min="0" max="{last}" value="0" style="flex:1">
<span data-count style="min-width:6em;text-align:right">1 / {count}</span>
</div></div>
<script>
(function () {{
  var frames = [{frames}], tries = 0;
  // The output may join the page only after this script has run (JupyterLab): look again shortly.
  function setUp() {{
    var root = document.getElementById("{id}");
    if (!root) {{ if (++tries < 50) setTimeout(setUp, 100); return; }}
    var image = root.querySelector("img"), slider = root.querySelector("input");
    var count = root.querySelector("[data-count]"), play = root.querySelector("[data-go=play]");
    var at = 0, timer = null;
    function show(i) {{
      at = Math.max(0, Math.min(frames.length - 1, i));
      image.src = "data:image/png;base64," + frames[at];
      slider.value = at;
      count.textContent = (at + 1) + " / " + frames.length;
    }}
    function stop() {{ clearInterval(timer); timer = null; play.innerHTML = "&#x25B6;&#xFE0E;"; }}
    function start() {{
      if (at === frames.length - 1) show(0);
      play.innerHTML = "&#x275A;&#x275A;";
      timer = setInterval(function () {{ if (at < frames.length - 1) show(at + 1); else stop(); }}, {interval});
    }}
    var moves = {{first: function () {{ return 0; }}, back: function () {{ return at - 1; }},
                 next: function () {{ return at + 1; }}, last: function () {{ return frames.length - 1; }}}};
    root.querySelectorAll("button").forEach(function (button) {{
      button.onclick = function () {{
        var go = button.getAttribute("data-go");
        if (go === "play") {{ if (timer) stop(); else start(); return; }}
        stop(); show(moves[go]());
      }};
    }});
    slider.oninput = function () {{ stop(); show(parseInt(slider.value, 10)); }};
    root.querySelector("[data-controls]").style.display = "flex";
  }}
  setTimeout(setUp, 0);
}})();
</script>"""


def animation_html(frames: Sequence[np.ndarray], fps: int = 30, every: int = 2, title: str | None = None,
                   width: int = ANIMATION_WIDTH) -> str:
    """A self-contained HTML player of ``frames`` ``(H, W, 3)`` uint8, showing every ``every``-th one.

    The frames are embedded as indexed PNGs (a few hundred bytes each) and shown scaled up
    by a whole factor to about ``width`` pixels, with crisp pixels; ``title`` goes above them.
    The HTML names no URL: it plays offline, and a saved notebook stays small.
    """
    shown = list(frames)[::every]
    if not shown:
        raise ValueError("animate() got no frames: record a rollout first")
    rows, cols = shown[0].shape[:2]
    scale = max(1, round(width / cols))
    encoded = [base64.b64encode(png_bytes(frame)).decode("ascii") for frame in shown]
    digest = hashlib.sha1("".join(encoded).encode() + (title or "").encode()).hexdigest()[:12]
    heading = (f'<div style="max-width:{scale * cols}px;text-align:center;font-size:14px;margin-bottom:4px">'
               f"{html.escape(title)}</div>\n") if title else ""
    return _PLAYER.format(
        id=f"flappy-animation-{digest}", title=heading, first=encoded[0], width=scale * cols, height=scale * rows,
        alt=html.escape(title or "animation", quote=True), last=len(shown) - 1, count=len(shown),
        frames=",".join(f'"{frame}"' for frame in encoded), interval=max(1, round(1000 * every / fps)),
    )


def animate(frames: Sequence[np.ndarray], fps: int = 30, every: int = 2, title: str | None = None,
            width: int = ANIMATION_WIDTH):
    """A notebook animation (``IPython.display.HTML``) of ``frames`` ``(H, W, 3)``; see :func:`animation_html`."""
    from IPython.display import HTML

    return HTML(animation_html(frames, fps=fps, every=every, title=title, width=width))
