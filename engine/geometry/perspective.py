"""A perspective (pinhole) view of the sphere: its rotation in the camera frame, pixel ↔ bearing.

A view looks at longitude ``yaw`` and latitude ``pitch`` of the camera frame (docs/conventions.md:
yaw 0 forward, +π/2 right; pitch up is positive) with a horizontal field of view ``fov`` (radians),
no roll. In the view's own frame (x right, y up, looking along −z) the pixel with continuous
coordinates ``(u, v)`` (origin at the top-left corner, centres at ``i + 0.5``, as for equirect
images) of a ``width × height`` image has the bearing

    x = (2u / W − 1) · tan(fov / 2),   y = (1 − 2v / H) · tan(fov / 2) · H / W,   z = −1

(square pixels). ``view_rotation`` maps the view's frame to the camera frame.
"""
from __future__ import annotations

import numpy as np


def view_rotation(yaw: float, pitch: float) -> np.ndarray:
    """(3, 3) view-to-camera rotation: R_y(−yaw) · R_x(pitch), so the view's −z is the bearing
    at longitude ``yaw``, latitude ``pitch``, and its x axis stays horizontal."""
    cy, sy = np.cos(-yaw), np.sin(-yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    r_y = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    r_x = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    return r_y @ r_x


def _check_fov(fov: float) -> float:
    fov = float(fov)
    if not 0.0 < fov < np.pi:
        raise ValueError(f"fov must be in (0, π) radians, got {fov}")
    return np.tan(0.5 * fov)


def perspective_to_bearing(u, v, yaw: float, pitch: float, fov: float, width: int, height: int) -> np.ndarray:
    """Unit bearings (…, 3) in the camera frame of perspective pixels (u, v)."""
    t = _check_fov(fov)
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    u, v = np.broadcast_arrays(u, v)
    d = np.stack([(2.0 * u / width - 1.0) * t, (1.0 - 2.0 * v / height) * t * height / width,
                  -np.ones_like(u)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d @ view_rotation(yaw, pitch).T


def bearing_to_perspective(d, yaw: float, pitch: float, fov: float, width: int,
                           height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, in_front) of camera-frame bearings: continuous pixel coordinates (unbounded) and
    whether the bearing points into the view's front half-space (else u, v are meaningless)."""
    t = _check_fov(fov)
    q = np.asarray(d, np.float64) @ view_rotation(yaw, pitch)        # into the view frame
    front = q[..., 2] < 0.0
    z = np.where(front, -q[..., 2], 1.0)
    u = 0.5 * width * (1.0 + q[..., 0] / z / t)
    v = 0.5 * height * (1.0 - q[..., 1] / z / (t * height / width))
    return u, v, front


def perspective_grid_bearings(yaw: float, pitch: float, fov: float, width: int, height: int) -> np.ndarray:
    """Bearings (H, W, 3) of every pixel centre of a perspective view."""
    u = np.arange(width, dtype=np.float64) + 0.5
    v = np.arange(height, dtype=np.float64) + 0.5
    return perspective_to_bearing(u[None, :], v[:, None], yaw, pitch, fov, width, height)
