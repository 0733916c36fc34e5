"""The viewport's camera and its pixel ↔ world mapping (Qt-free): where the user looks in the 360°
frame (yaw, pitch, field of view, or the flat equirect view of the whole sphere), which rendered
view that is (``composite.View``), and, for one video frame, the ray under a viewport pixel and
the viewport pixel of a world point (``Projector``) — the one mapping that picking, dropping, the
overlays and the gizmo share, so what they draw lines up with the composited image.

The rendered frame is the levelled world's orientation (``stabilised``: the horizon level as the
user turns) or the footage's own (the camera's rotation); either way its centre is the camera's
at that frame. Every function works in device pixels of the viewport, centres at i + 0.5.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from panocomp.app.pipeline.composite import View
from panocomp.engine.geometry import bearing_to_pixel, perspective_to_bearing, pixel_to_bearing, view_rotation

MIN_FOV = math.radians(10.0)
MAX_FOV = math.radians(140.0)
MAX_PITCH = math.radians(89.0)
ZOOM_STEP = 0.9            # field of view × this per wheel notch (120 units of angleDelta)
SEAM_SUBDIVIDE_DEG = 2.0   # world segments are drawn as pieces of at most this angle


@dataclass
class ViewCamera:
    """Where the viewport looks: ``yaw`` / ``pitch`` (radians, the rendered frame's longitude and
    latitude), horizontal ``fov``; ``flat``: the whole sphere as an equirect image instead."""

    yaw: float = 0.0
    pitch: float = 0.0
    fov: float = math.radians(90.0)
    flat: bool = False
    stabilised: bool = True

    def turn(self, dx: float, dy: float, width: int) -> None:
        """Drag the background by (dx, dy) device pixels: the point under the cursor follows it."""
        if self.flat:
            return
        per_px = 2.0 * math.tan(0.5 * self.fov) / max(width, 1)      # at the view centre
        self.yaw = _wrap(self.yaw - math.atan(dx * per_px))
        self.pitch = float(np.clip(self.pitch + math.atan(dy * per_px), -MAX_PITCH, MAX_PITCH))

    def zoom(self, notches: float) -> None:
        """Wheel up (positive) narrows the field of view."""
        self.fov = float(np.clip(self.fov * ZOOM_STEP ** notches, MIN_FOV, MAX_FOV))

    def look_at(self, direction, radius_angle: float | None = None) -> None:
        """Turn to a bearing of the rendered frame; ``radius_angle``: fit an object that wide."""
        d = np.asarray(direction, np.float64)
        d = d / np.linalg.norm(d)
        self.yaw = math.atan2(d[0], -d[2])
        self.pitch = float(np.clip(math.asin(float(np.clip(d[1], -1.0, 1.0))), -MAX_PITCH, MAX_PITCH))
        if radius_angle is not None:
            self.fov = float(np.clip(6.0 * radius_angle, math.radians(30.0), math.radians(100.0)))

    def flat_rect(self, width: int, height: int) -> tuple[int, int, int, int]:
        """(x, y, w, h) of the 2:1 equirect image letterboxed in a width × height viewport."""
        w = max(2, min(width, 2 * height) // 2 * 2)
        h = w // 2
        return (width - w) // 2, (height - h) // 2, w, h

    def view(self, width: int, height: int, scale: float = 1.0, samples: int | None = None) -> View:
        """The compositor's view of this camera in a viewport of that size (device pixels), rendered
        at ``scale`` of it with ``samples`` MSAA samples (a cheaper frame while the user interacts)."""
        extra = {"samples": samples} if "samples" in View.__dataclass_fields__ else {}
        if self.flat:
            _, _, w, h = self.flat_rect(width, height)
            w = max(2, int(round(w * scale)) // 2 * 2)
            return View(projection="equirect", size=(w, w // 2), stabilised=self.stabilised, **extra)
        size = (max(1, int(round(width * scale))), max(1, int(round(height * scale))))
        return View(projection="perspective", size=size, yaw=self.yaw, pitch=self.pitch, fov=self.fov,
                    stabilised=self.stabilised, **extra)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Projector:
    """Viewport pixels ↔ the world for one frame: the rendered frame's eye-to-world ``rotation``
    (identity when stabilised, the camera's rotation otherwise), the camera ``centre``."""

    def __init__(self, camera: ViewCamera, width: int, height: int, rotation, centre):
        self.camera = camera
        self.width, self.height = int(width), int(height)
        self.rotation = np.asarray(rotation, np.float64).reshape(3, 3)
        self.centre = np.asarray(centre, np.float64).reshape(3)
        self.flat = camera.flat
        self.rect = camera.flat_rect(self.width, self.height) if self.flat else (0, 0, self.width, self.height)
        self.view_rot = None if self.flat else view_rotation(camera.yaw, camera.pitch)

    # -- pixels to the world -------------------------------------------------------------------
    def bearing(self, x: float, y: float) -> np.ndarray | None:
        """Unit bearing in the rendered frame under viewport pixel (x, y); None off the image."""
        cam = self.camera
        if self.flat:
            x0, y0, w, h = self.rect
            u, v = x - x0, y - y0
            if not (0.0 <= u <= w and 0.0 <= v <= h):
                return None
            return pixel_to_bearing(u, v, w, h)
        return perspective_to_bearing(x, y, cam.yaw, cam.pitch, cam.fov, self.width, self.height)

    def ray(self, x: float, y: float) -> np.ndarray | None:
        """Unit world direction from the camera centre through viewport pixel (x, y)."""
        d = self.bearing(x, y)
        return None if d is None else self.rotation @ d

    def video_pixel(self, x: float, y: float, camera_rotation, video_size) -> tuple[float, float] | None:
        """The footage's equirect pixel (its own camera orientation, ``camera_rotation`` = R_wc of the
        frame) seen under viewport pixel (x, y): what ``scene_edit.place_object(pixel=…)`` takes."""
        ray = self.ray(x, y)
        if ray is None:
            return None
        u, v = bearing_to_pixel(np.asarray(camera_rotation, np.float64).T @ ray, *video_size)
        return float(u), float(v)

    # -- the world to pixels -------------------------------------------------------------------
    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) viewport pixels of world points and (N,) whether each is drawn (in front)."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        d = (p - self.centre) @ self.rotation          # into the rendered frame
        if self.flat:
            x0, y0, w, h = self.rect
            u, v = bearing_to_pixel(d, w, h)
            ok = np.linalg.norm(d, axis=1) > 1e-12
            return np.stack([u + x0, v + y0], axis=1), ok
        q = d @ self.view_rot                           # into the view's frame (looks along −z)
        t = math.tan(0.5 * self.camera.fov)
        front = q[:, 2] < -1e-9
        z = np.where(front, -q[:, 2], 1.0)
        u = 0.5 * self.width * (1.0 + q[:, 0] / z / t)
        v = 0.5 * self.height * (1.0 - q[:, 1] / z / (t * self.height / self.width))
        return np.stack([u, v], axis=1), front

    def segments(self, a, b) -> np.ndarray:
        """(M, 2, 2) viewport segments of the world segments a[i]–b[i], cut into pieces of at most
        SEAM_SUBDIVIDE_DEG as seen from the camera (straight in a perspective view, curved in the
        flat one); pieces behind the eye or across the flat view's seam are left out."""
        a = np.asarray(a, np.float64).reshape(-1, 3)
        b = np.asarray(b, np.float64).reshape(-1, 3)
        if not len(a):
            return np.zeros((0, 2, 2))
        da, db = a - self.centre, b - self.centre
        na = np.linalg.norm(da, axis=1)
        nb = np.linalg.norm(db, axis=1)
        cos = np.einsum("ij,ij->i", da, db) / np.maximum(na * nb, 1e-18)
        angle = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        pieces = np.clip(np.ceil(angle / SEAM_SUBDIVIDE_DEG), 1, 256).astype(int)
        seg_of = np.repeat(np.arange(len(a)), pieces)
        start = np.repeat(np.cumsum(pieces) - pieces, pieces)
        k = np.arange(len(seg_of)) - start
        n = pieces[seg_of]
        t0, t1 = (k / n)[:, None], ((k + 1) / n)[:, None]
        p0 = a[seg_of] + (b[seg_of] - a[seg_of]) * t0
        p1 = a[seg_of] + (b[seg_of] - a[seg_of]) * t1
        (q0, ok0), (q1, ok1) = self.project(p0), self.project(p1)
        keep = ok0 & ok1
        if self.flat:
            keep &= np.abs(q1[:, 0] - q0[:, 0]) < 0.5 * self.rect[2]
        else:                                            # nothing absurdly far off screen
            lim = 8.0 * max(self.width, self.height)
            keep &= np.all(np.abs(np.concatenate([q0, q1], axis=1)) < lim, axis=1)
        return np.stack([q0[keep], q1[keep]], axis=1)

    def polyline(self, points) -> np.ndarray:
        """Viewport segments of a world polyline."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        return self.segments(p[:-1], p[1:]) if len(p) > 1 else np.zeros((0, 2, 2))

    def pixels_per_unit_at(self, point) -> float:
        """Roughly how many viewport pixels one world unit spans at ``point`` (gizmo sizing)."""
        dist = max(float(np.linalg.norm(np.asarray(point, np.float64) - self.centre)), 1e-9)
        if self.flat:
            return self.rect[2] / (2.0 * math.pi) / dist
        return 0.5 * self.width / math.tan(0.5 * self.camera.fov) / dist


__all__ = ["ViewCamera", "Projector", "MIN_FOV", "MAX_FOV"]
