"""The two views of the sphere the tracker works in: the frame itself and its pole copy, both padded.

KLT has no notion of the seam or the poles. So every frame is seen twice: as it is (view
``EQUIRECT``) and rotated 90° about the camera x axis (view ``ROTATED``,
``rotate_equirect(frame, POLE_ROTATION)``: zenith and nadir on its equator). Both are padded left
and right by ``margin`` wrapped columns, so a KLT window never meets the seam. This module makes
those padded images (from maps computed once per working size) and converts points between the
views; pixel ↔ bearing goes through ``engine.geometry`` (docs/conventions.md).
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from panocomp.engine.geometry import (
    bearing_to_pixel,
    pixel_grid_bearings,
    pixel_to_bearing,
    rotation_from_rotvec,
)

from .params import TrackingParams

__all__ = ["EQUIRECT", "ROTATED", "POLE_ROTATION", "SphereViews", "ViewImages", "wrap_half"]

EQUIRECT = 0
"""View of a point tracked in the frame itself."""
ROTATED = 1
"""View of a point tracked in the pole copy."""

#: The rotation of the pole-tracking copy: ``rotate_equirect(frame, POLE_ROTATION)`` — 90° about
#: the camera x axis. Its output pixel with bearing d' shows the frame's bearing ``R d'``; the
#: zenith lands on its image centre, the nadir on its seam.
POLE_ROTATION = rotation_from_rotvec(np.array([0.5 * np.pi, 0.0, 0.0]))


def wrap_half(du, width: int):
    """Horizontal pixel difference taken the short way round, in [−W/2, W/2)."""
    return np.mod(np.asarray(du, np.float64) + 0.5 * width, width) - 0.5 * width


class SphereViews:
    """Padded images of both views and point conversions for one working size."""

    def __init__(self, width: int, height: int, params: TrackingParams, mask: np.ndarray | None):
        self.width, self.height = width, height
        self.margin = params.margin_px
        self.padded_cols = np.arange(-self.margin, width + self.margin) % width
        self.view_to_frame = np.stack([np.eye(3), POLE_ROTATION])   # view bearing → frame bearing
        # The pole copy is rotate_equirect(frame, R) (engine.geometry): its maps are computed once
        # here exactly as rotate_equirect/sample_equirect compute them, then reused every frame;
        # the output is the padded copy directly (padding = wrapped columns).
        grid = pixel_grid_bearings(width, height)
        dirs = grid @ POLE_ROTATION.T
        u, v = bearing_to_pixel(dirs, width, height)
        self.map_x = np.ascontiguousarray((u + 0.5).astype(np.float32)[:, self.padded_cols])
        self.map_y = np.ascontiguousarray((v + 0.5).astype(np.float32)[:, self.padded_cols])
        # frame latitude of every pixel of both views (for the detection regions)
        lat_rot = np.arcsin(np.clip(dirs[..., 1], -1.0, 1.0))
        lat_eq = np.arcsin(np.clip(grid[..., 1], -1.0, 1.0))
        del grid, dirs, u, v
        pole = math.radians(params.pole_latitude_deg)
        region_eq = np.abs(lat_eq) <= pole
        region_rot = np.abs(lat_rot) > pole
        self.usable = mask
        """(H, W) bool of the frame: where features may be (None: everywhere)."""
        if mask is not None:
            region_eq &= mask
            w, m = width, self.margin
            region_rot &= self.rotate(mask.astype(np.uint8) * 255)[:, m:m + w] > 127
        self.detection_region = (region_eq, region_rot)
        """Per view, (H, W) bool: the pixels where that view detects (each sphere point in one)."""
        # area (solid angle) share of each detection region, for splitting the feature budget
        # (a pixel of either copy covers a solid angle ∝ cos of its latitude in that copy's grid)
        area = np.cos(lat_eq)
        a_eq, a_rot = float(area[region_eq].sum()), float(area[region_rot].sum())
        tot = a_eq + a_rot
        self.area_share = (a_eq / tot, a_rot / tot) if tot > 0 else (0.0, 0.0)
        # rows containing each region (detection runs on that band only)
        self.detection_rows = []
        for reg in self.detection_region:
            rr = np.flatnonzero(reg.any(axis=1))
            if rr.size == 0:
                self.detection_rows.append((0, 0))
            else:
                pad = params.block_size + 2
                self.detection_rows.append((max(0, int(rr[0]) - pad), min(height, int(rr[-1]) + 1 + pad)))

    # --- images ---
    def pad(self, grey: np.ndarray) -> np.ndarray:
        m, w = self.margin, self.width
        if m <= w:
            return np.concatenate([grey[:, w - m:], grey, grey[:, :m]], axis=1)
        return np.ascontiguousarray(grey[:, self.padded_cols])

    def rotate(self, grey: np.ndarray) -> np.ndarray:
        """Padded pole copy: columns m … m+W−1 equal ``rotate_equirect(grey, POLE_ROTATION)``."""
        w = self.width
        # the sphere padding of engine.geometry.sample_equirect: one row across each pole (the
        # row rolled by half a turn) and one wrapped column on each side
        top = np.roll(grey[:1], w // 2, axis=1)
        bottom = np.roll(grey[-1:], w // 2, axis=1)
        tall = np.concatenate([top, grey, bottom], axis=0)
        src = np.concatenate([tall[:, -1:], tall, tall[:, :1]], axis=1)
        return cv2.remap(src, self.map_x, self.map_y, interpolation=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    # --- points ---
    def convert(self, u, v, src: int, dst: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixel position in view ``src`` → view ``dst`` (``EQUIRECT`` / ``ROTATED``)."""
        if src == dst or np.size(u) == 0:
            return np.asarray(u, np.float64), np.asarray(v, np.float64)
        d = pixel_to_bearing(u, v, self.width, self.height)
        # rotated copy: pixel with bearing d' shows frame bearing R d'  →  d' = Rᵀ d
        d = d @ POLE_ROTATION if dst == ROTATED else d @ POLE_ROTATION.T
        return bearing_to_pixel(d, self.width, self.height)

    def to_frame(self, u, v, view) -> tuple[np.ndarray, np.ndarray]:
        """Positions in their views (``view`` per point) → frame pixel positions."""
        u = np.array(u, np.float64)
        v = np.array(v, np.float64)
        rot = view == ROTATED
        if rot.any():
            u[rot], v[rot] = self.convert(u[rot], v[rot], ROTATED, EQUIRECT)
        return u, v

    def move(self, u, v, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel positions moved by a bearing rotation ``q`` (3×3, or one per point)."""
        e = pixel_to_bearing(u, v, self.width, self.height)
        e = e @ q.T if q.ndim == 2 else np.einsum("nij,nj->ni", q, e)
        return bearing_to_pixel(e, self.width, self.height)

    def frame_bearings(self, u, v, view) -> np.ndarray:
        """Frame bearings of positions in their views (``view`` per point; u may be unwrapped)."""
        e = pixel_to_bearing(np.mod(u, self.width), v, self.width, self.height)
        return np.einsum("nij,nj->ni", self.view_to_frame[view], e)

    def latitude(self, u_frame, v_frame) -> np.ndarray:
        d = pixel_to_bearing(u_frame, v_frame, self.width, self.height)
        return np.arcsin(np.clip(d[..., 1], -1.0, 1.0))

    def usable_at(self, u_frame, v_frame) -> np.ndarray:
        if self.usable is None:
            return np.ones(np.shape(u_frame), bool)
        c = np.clip(np.floor(u_frame).astype(np.int64), 0, self.width - 1)
        r = np.clip(np.floor(v_frame).astype(np.int64), 0, self.height - 1)
        return self.usable[r, c]


class ViewImages:
    """Padded images (both views) of the frames in use, built lazily, dropped when unused."""

    def __init__(self, grey, views: SphereViews):
        self.grey = grey
        self.views = views
        self.padded: dict[tuple[int, int], np.ndarray] = {}

    def get(self, frame: int, view: int) -> np.ndarray:
        key = (frame, view)
        img = self.padded.get(key)
        if img is None:
            g = np.ascontiguousarray(self.grey[frame])
            img = self.views.pad(g) if view == EQUIRECT else self.views.rotate(g)
            self.padded[key] = img
        return img

    def retain(self, keys: set) -> None:
        """Drop every image but those of these ``(frame, view)`` keys."""
        for k in [k for k in self.padded if k not in keys]:
            del self.padded[k]
