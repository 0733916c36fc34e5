"""The key lights' handles on the view (Qt-free): a sun symbol where each light's direction points,
drawn through the viewport's projector and hit-tested in viewport pixels; dragging one turns the
light towards the ray under the cursor (the lighting panel makes the undoable edit)."""
from __future__ import annotations

import numpy as np

HANDLE_PX = 9.0             # the symbol's radius
HIT_PX = 13.0
COLOUR = (1.0, 0.86, 0.25, 1.0)
SELECTED_COLOUR = (1.0, 0.55, 0.1, 1.0)


def handle_pixels(projector, handles) -> list[tuple[int, np.ndarray]]:
    """(light index, viewport pixel) of every handle in view; ``handles``: (index, world direction)."""
    out = []
    for index, direction in handles:
        d = np.asarray(direction, np.float64).reshape(3)
        n = np.linalg.norm(d)
        if n < 1e-12:
            continue
        (uv,), (ok,) = projector.project((projector.centre + d / n)[None])
        if ok and -50 <= uv[0] <= projector.width + 50 and -50 <= uv[1] <= projector.height + 50:
            out.append((int(index), uv))
    return out


def hit(pixels, x: float, y: float) -> int | None:
    best, where = HIT_PX, None
    for index, uv in pixels:
        d = float(np.hypot(uv[0] - x, uv[1] - y))
        if d <= best:
            best, where = d, index
    return where


def draw(canvas, pixels, selected: int | None = None) -> None:
    t = np.linspace(0.0, 2.0 * np.pi, 25)
    ring = np.stack([np.cos(t), np.sin(t)], axis=1)
    rays = np.linspace(0.0, 2.0 * np.pi, 9)[:-1]
    for index, uv in pixels:
        colour = SELECTED_COLOUR if index == selected else COLOUR
        canvas.polygon(uv + 0.55 * HANDLE_PX * ring, colour)
        circle = uv + HANDLE_PX * ring
        canvas.segments(np.stack([circle[:-1], circle[1:]], axis=1), colour, 1.5)
        r = np.stack([np.cos(rays), np.sin(rays)], axis=1)
        canvas.segments(np.stack([uv + 1.3 * HANDLE_PX * r, uv + 1.8 * HANDLE_PX * r], axis=1), colour, 1.5)


__all__ = ["handle_pixels", "hit", "draw", "HIT_PX"]
