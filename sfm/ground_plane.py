"""The ground plane under the camera path: up direction, camera height and metric scale.

RANSAC over sparse points. Automatic mode looks for the dominant plane *below* the cameras: its
normal must point within ``max_tilt_deg`` of the cameras' mean up axis, and every camera must lie
on its upper side.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.errors import InputError

MAX_TILT_DEG = 45.0
ITERATIONS = 500


@dataclass
class GroundPlane:
    normal: np.ndarray
    """Unit normal pointing up (towards the cameras)."""
    offset: float
    """Plane: normal·x + offset = 0."""
    inliers: np.ndarray
    camera_height: float
    """Median height of the camera centres above the plane (same unit as the points)."""

    def height_of(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, np.float64) @ self.normal + self.offset

    def to_dict(self) -> dict:
        return {"normal": self.normal.tolist(), "offset": self.offset,
                "inliers": int(self.inliers.sum()), "camera_height": self.camera_height}


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (normal, offset); raises InputError for < 3 or collinear points."""
    p = np.asarray(points, np.float64)
    if len(p) < 3 or not np.all(np.isfinite(p)):
        raise InputError(f"a plane needs at least 3 finite points, got {len(p)}")
    c = p.mean(0)
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    if s[1] <= 1e-9 * max(s[0], 1e-300):
        raise InputError("the selected points are collinear (or coincide): no unique plane")
    n = vt[2]
    return n, float(-n @ c)


def fit_ground_plane(points: np.ndarray, camera_centres: np.ndarray, camera_up: np.ndarray | None = None,
                     threshold: float | None = None, seed: int = 0) -> GroundPlane:
    """Dominant plane below the camera path (or through a user selection when few points)."""
    p = np.asarray(points, np.float64)
    p = p[np.all(np.isfinite(p), axis=1)]
    cams = np.asarray(camera_centres, np.float64).reshape(-1, 3)
    if len(p) < 3:
        raise InputError(f"a ground plane needs at least 3 points, got {len(p)}")
    scale = float(np.median(np.linalg.norm(p - np.median(p, 0), axis=1))) or 1.0
    thr = threshold if threshold is not None else 0.01 * scale
    up = None if camera_up is None else np.asarray(camera_up, np.float64) / np.linalg.norm(camera_up)
    rng = np.random.default_rng(seed)
    best, best_count = None, 0
    idx = rng.integers(0, len(p), (ITERATIONS, 3))
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-12 * scale * scale
    n = n[good] / norm[good, None]
    a = a[good]
    d = -np.sum(n * a, axis=1)
    # orient each normal towards the cameras
    side = np.median(cams @ n.T + d, axis=0)
    n = np.where(side[:, None] < 0, -n, n)
    d = np.where(side < 0, -d, d)
    ok = np.all(cams @ n.T + d > 0, axis=0)
    if up is not None:
        ok &= n @ up >= np.cos(np.deg2rad(MAX_TILT_DEG))
    for i in np.flatnonzero(ok):
        count = int(np.sum(np.abs(p @ n[i] + d[i]) < thr))
        if count > best_count:
            best, best_count = i, count
    if best is None:
        raise InputError("no plane below the camera path was found among the points")
    inl = np.abs(p @ n[best] + d[best]) < thr
    normal, offset = fit_plane(p[inl]) if inl.sum() >= 3 else (n[best], float(d[best]))
    if np.median(cams @ normal + offset) < 0:
        normal, offset = -normal, -offset
    heights = cams @ normal + offset
    return GroundPlane(normal, float(offset), np.abs(p @ normal + offset) < thr, float(np.median(heights)))
