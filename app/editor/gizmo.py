"""The transform gizmo (Qt-free): a move / rotate / scale handle per world axis at the selection's
pivot, a constant size on screen, drawn through the viewport's projector and hit-tested in
viewport pixels. Dragging a handle runs the same modal transform as G / R / S with that axis."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MODES = ("move", "rotate", "scale")
AXIS_NAMES = "XYZ"
AXIS_COLOURS = ((0.95, 0.3, 0.32, 1.0), (0.45, 0.85, 0.25, 1.0), (0.3, 0.55, 1.0, 1.0))
FREE_COLOUR = (1.0, 1.0, 1.0, 0.9)
HOVER_COLOUR = (1.0, 0.85, 0.3, 1.0)
SIZE_PX = 80.0          # handle length on screen
HIT_PX = 8.0            # how close the cursor must be to a handle
FREE = -1               # the centre handle: move on the ground plane / scale uniformly


@dataclass
class Handle:
    axis: int                  # 0, 1, 2 or FREE
    segments: np.ndarray       # (M, 2, 2) viewport pixels
    tip: np.ndarray | None     # (2,) where the arrow head / box goes
    direction: np.ndarray | None   # (2,) unit screen direction at the tip


def handles(mode: str, projector, pivot) -> list[Handle]:
    """The handles of ``mode`` at world ``pivot`` as the projector shows them."""
    pivot = np.asarray(pivot, np.float64).reshape(3)
    (centre,), (ok,) = projector.project(pivot[None])
    if not ok:
        return []
    length = SIZE_PX / max(projector.pixels_per_unit_at(pivot), 1e-12)
    out = []
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = 1.0
        if mode == "rotate":
            u, v = np.roll(e, 1), np.roll(e, 2)
            t = np.linspace(0.0, 2.0 * np.pi, 65)
            ring = pivot + 0.8 * length * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
            out.append(Handle(axis, projector.polyline(ring), None, None))
            continue
        segs = projector.segments(pivot[None] + 0.15 * length * e, pivot[None] + length * e)
        if not len(segs):
            continue
        tip = segs[-1, 1]
        d = tip - segs[-1, 0]
        n = np.linalg.norm(d)
        out.append(Handle(axis, segs, tip, d / n if n > 1e-9 else np.array([1.0, 0.0])))
    if mode in ("move", "scale"):
        t = np.linspace(0.0, 2.0 * np.pi, 25)
        circle = centre + 7.0 * np.stack([np.cos(t), np.sin(t)], axis=1)
        out.append(Handle(FREE, np.stack([circle[:-1], circle[1:]], axis=1), None, None))
    return out


def _distance_to_segments(p, segs) -> float:
    if not len(segs):
        return np.inf
    a, b = segs[:, 0], segs[:, 1]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


def hit(hs: list[Handle], x: float, y: float) -> int | None:
    """The axis (or FREE) of the handle under (x, y), None when none is within HIT_PX."""
    p = np.array([x, y], np.float64)
    best, where = HIT_PX, None
    for h in hs:
        d = _distance_to_segments(p, h.segments)
        if h.tip is not None:
            d = min(d, float(np.linalg.norm(p - h.tip)))
        if h.axis == FREE:
            d = min(d, max(0.0, float(np.linalg.norm(p - h.segments[:, 0].mean(axis=0))) - 7.0))
        if d <= best:
            best, where = d, h.axis
    return where


def draw(canvas, mode: str, hs: list[Handle], hover: int | None = None) -> None:
    for h in hs:
        colour = HOVER_COLOUR if h.axis == hover else (FREE_COLOUR if h.axis == FREE else AXIS_COLOURS[h.axis])
        canvas.segments(h.segments, colour, 3.0 if h.axis == hover else 2.0)
        if h.tip is None:
            continue
        d = h.direction
        n = np.array([-d[1], d[0]])
        if mode == "move":
            canvas.polygon([h.tip + 12.0 * d, h.tip + 5.0 * n, h.tip - 5.0 * n], colour)
        else:
            c = h.tip + 4.0 * d
            canvas.polygon([c + 5.0 * (d + n), c + 5.0 * (n - d), c - 5.0 * (d + n), c + 5.0 * (d - n)], colour)


def axis_line(projector, pivot, axis: int, length: float):
    """Viewport segments of the constraint line through ``pivot`` along world ``axis``."""
    e = np.zeros(3)
    e[axis] = 1.0
    p = np.asarray(pivot, np.float64).reshape(3)
    return projector.segments((p - length * e)[None], (p + length * e)[None])


__all__ = ["MODES", "AXIS_NAMES", "AXIS_COLOURS", "FREE", "Handle", "handles", "hit", "draw", "axis_line"]
