"""Blender's modal transforms (Qt-free): G / R / S (or a gizmo handle) starts one on the selection,
X / Y / Z constrain it to a world axis (Shift: to the plane across that axis), the mouse drives it,
Ctrl snaps, confirm keeps it, cancel puts everything back.

While it runs, every mouse move is an edit pushed to the undo stack with the same ``merge_key``,
so the panels follow live and the whole drag is ONE undo step (``EditCommand`` merges them);
cancelling undoes that step. Several selected objects move as one :class:`GroupEdit`.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from panocomp.app.pipeline import edits
from panocomp.engine.geometry import matrix_to_quat, quat_canonical, quat_multiply, rotation_from_rotvec
from panocomp.engine.scene import channel_at

KINDS = {"move": "Move", "rotate": "Rotate", "scale": "Scale"}
SNAP_MOVE_M = 0.1           # Ctrl: moves in steps of 10 cm (scene units without a scale)
SNAP_ROTATE_DEG = 5.0
SNAP_SCALE = 0.1
MIN_SCALE = 1e-3
_keys = itertools.count(1)


@dataclass
class GroupEdit:
    """Several objects' ReplaceObject edits as one undo step (a multi-selection's transform)."""

    parts: list
    text: str = ""
    merge_key: str | None = None

    def do(self, doc) -> None:
        for p in self.parts:
            p.do(doc)

    def undo(self, doc) -> None:
        for p in reversed(self.parts):
            p.undo(doc)

    def merge(self, other) -> bool:
        if (not isinstance(other, GroupEdit) or other.merge_key is None or other.merge_key != self.merge_key
                or [p.after.id for p in other.parts] != [p.after.id for p in self.parts]):
            return False
        for mine, theirs in zip(self.parts, other.parts):
            mine.after = theirs.after
        return True


def _closest_on_line(origin, direction, ray_origin, ray_dir) -> float | None:
    """Parameter t of the point origin + t·direction closest to the ray (None when parallel)."""
    w = origin - ray_origin
    a, b, c = direction @ direction, direction @ ray_dir, ray_dir @ ray_dir
    d, e = direction @ w, ray_dir @ w
    den = a * c - b * b
    if abs(den) < 1e-9:
        return None
    return float((b * e - c * d) / den)


def _plane_hit(point, normal, ray_origin, ray_dir) -> np.ndarray | None:
    den = float(normal @ ray_dir)
    if abs(den) < 1e-6:
        return None
    t = float(normal @ (point - ray_origin)) / den
    return None if t <= 0 else ray_origin + t * ray_dir


def _snap(v, step):
    return np.round(np.asarray(v, np.float64) / step) * step


@dataclass
class ModalTransform:
    """One transform in progress over ``ids`` of ``doc``; ``start`` the cursor (viewport pixels)
    when it began. ``metres_per_unit``: the scene's scale (snapping and the status text)."""

    doc: object
    ids: tuple[str, ...]
    kind: str                          # "move" | "rotate" | "scale"
    start: tuple[float, float]
    metres_per_unit: float | None = None
    axis: int | None = None            # world axis 0/1/2; None: free
    plane: bool = False                # constrained to the plane across ``axis`` instead
    merge_key: str = field(default_factory=lambda: f"modal-{next(_keys)}")
    pushed: bool = False               # an edit of this transform is on the undo stack
    text: str = ""

    def __post_init__(self):
        t = self.doc.time
        objs = [self.doc.object(i) for i in self.ids]
        self.pos0 = {o.id: channel_at(o, "position", t) for o in objs}
        self.rot0 = {o.id: channel_at(o, "rotation", t) for o in objs}
        self.scale0 = {o.id: channel_at(o, "scale", t) for o in objs}
        self.pivot = np.mean([self.pos0[i] for i in self.ids], axis=0)
        self.text = self._describe(None)

    # -- constraints -----------------------------------------------------------------------------
    def constrain(self, axis: int, plane: bool = False) -> None:
        """X / Y / Z (Shift: the plane across it); the same key again frees it."""
        if self.axis == axis and self.plane == plane:
            self.axis, self.plane = None, False
        else:
            self.axis, self.plane = axis, plane

    # -- the values at a cursor position ---------------------------------------------------------
    def values(self, projector, x: float, y: float, snap: bool = False) -> dict[str, dict]:
        """Per object id: the channels (position / rotation / scale) at cursor (x, y)."""
        if self.kind == "move":
            delta = self._move_delta(projector, x, y)
            if delta is None:
                return {}
            if snap:
                delta = _snap(delta, SNAP_MOVE_M / (self.metres_per_unit or 1.0))
            self.text = self._describe(delta)
            return {i: {"position": self.pos0[i] + delta} for i in self.ids}
        (cs,), (ok,) = projector.project(self.pivot[None])
        if not ok:
            return {}
        v0, v1 = np.subtract(self.start, cs), np.subtract((x, y), cs)
        if self.kind == "rotate":
            # screen angles counter-clockwise (the viewport's y points down)
            angle = math.atan2(-v1[1], v1[0]) - math.atan2(-v0[1], v0[0])
            angle = (angle + math.pi) % (2.0 * math.pi) - math.pi
            to_eye = projector.centre - self.pivot
            if self.axis is None:
                axis = to_eye / max(np.linalg.norm(to_eye), 1e-12)
            else:
                axis = np.eye(3)[self.axis]
                if axis @ to_eye < 0:                 # the axis points away: the screen turns the other way
                    angle = -angle
            if snap:
                angle = math.radians(_snap(math.degrees(angle), SNAP_ROTATE_DEG))
            r = rotation_from_rotvec(axis * angle)
            q = matrix_to_quat(r)
            self.text = self._describe(math.degrees(angle))
            return {i: {"rotation": quat_canonical(quat_multiply(q, self.rot0[i])),
                        "position": self.pivot + r @ (self.pos0[i] - self.pivot)} for i in self.ids}
        factor = float(np.linalg.norm(v1) / max(np.linalg.norm(v0), 1.0))
        if snap:
            factor = float(_snap(factor, SNAP_SCALE))
        factor = max(factor, MIN_SCALE)
        f3 = np.ones(3) * factor if self.axis is None else np.where(np.arange(3) == self.axis, factor, 1.0)
        self.text = self._describe(factor)
        return {i: {"scale": np.maximum(self.scale0[i] * f3, MIN_SCALE * np.abs(self.scale0[i])),
                    "position": self.pivot + f3 * (self.pos0[i] - self.pivot)} for i in self.ids}

    def _move_delta(self, projector, x, y):
        r0, r1 = projector.ray(*self.start), projector.ray(x, y)
        if r0 is None or r1 is None:
            return None
        c = projector.centre
        if self.axis is not None and not self.plane:
            e = np.eye(3)[self.axis]
            t0, t1 = _closest_on_line(self.pivot, e, c, r0), _closest_on_line(self.pivot, e, c, r1)
            return None if t0 is None or t1 is None else (t1 - t0) * e
        across = self.axis if self.axis is not None else 1        # free: on the horizontal plane
        normal = np.eye(3)[across]
        h0, h1 = _plane_hit(self.pivot, normal, c, r0), _plane_hit(self.pivot, normal, c, r1)
        if h0 is not None and h1 is not None:
            delta = h1 - h0
            delta[across] = 0.0                   # exactly in the plane
            return delta
        normal = (c - self.pivot) / max(np.linalg.norm(c - self.pivot), 1e-12)   # seen edge-on: facing the eye
        h0, h1 = _plane_hit(self.pivot, normal, c, r0), _plane_hit(self.pivot, normal, c, r1)
        return None if h0 is None or h1 is None else h1 - h0

    def edit(self, values: dict[str, dict]):
        """The undoable edit of these values (``GroupEdit`` of one ``edits.transform`` per object)."""
        parts = [edits.transform(self.doc, i, text=self.text or KINDS[self.kind], merge_key=self.merge_key, **ch)
                 for i, ch in values.items()]
        return GroupEdit(parts, self.text or KINDS[self.kind], self.merge_key)

    # -- words --------------------------------------------------------------------------------
    def _describe(self, amount) -> str:
        where = "" if self.axis is None else (" across " if self.plane else " along ") + "XYZ"[self.axis]
        what = KINDS[self.kind] + where
        if amount is None:
            return what
        if self.kind == "move":
            mpu = self.metres_per_unit
            d = np.asarray(amount) * (mpu or 1.0)
            unit = " m" if mpu else " units"
            if self.axis is not None and not self.plane:
                return f"{what}: {d[self.axis]:+.3f}{unit}"
            return f"{what}: " + ", ".join(f"{'xyz'[k]} {v:+.3f}" for k, v in enumerate(d)) + unit
        if self.kind == "rotate":
            return f"{what}: {amount:+.1f}°"
        return f"{what}: ×{amount:.3f}"


__all__ = ["ModalTransform", "GroupEdit", "KINDS", "SNAP_MOVE_M", "SNAP_ROTATE_DEG", "SNAP_SCALE"]
