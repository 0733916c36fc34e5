"""The cameras the renderer draws with: cube faces around the camera centre, perspective views,
their OpenGL view and projection matrices (column vectors, right-handed eye space looking along −z)."""
from __future__ import annotations

import math

import numpy as np

from panocomp.engine.geometry import view_rotation

#: view-to-camera rotations of the six 90° cube faces: forward, right, back, left, up, down
CUBE_FACES = np.stack([view_rotation(0.0, 0.0), view_rotation(0.5 * np.pi, 0.0), view_rotation(np.pi, 0.0),
                       view_rotation(-0.5 * np.pi, 0.0), view_rotation(0.0, 0.5 * np.pi),
                       view_rotation(0.0, -0.5 * np.pi)])
#: texels of overlap beyond each face edge, so bilinear lookups near an edge stay inside the face
FACE_GUARD_PX = 2


def face_size_for(width: int) -> int:
    """Cube face size (texels, guard excluded) for an equirect ``width``: a face texel at the face
    centre (2/F rad) is a little finer than an equirect pixel at the equator (2π/W rad)."""
    return max(8, int(np.ceil(width / 3.0)))


def view_matrix(rotation: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(4, 4) world-to-eye of an eye with eye-to-world ``rotation`` at ``centre``."""
    r = np.asarray(rotation, np.float64).reshape(3, 3)
    m = np.eye(4)
    m[:3, :3] = r.T
    m[:3, 3] = -r.T @ np.asarray(centre, np.float64).reshape(3)
    return m


def projection_matrix(tan_half_x: float, aspect: float, near: float, far: float) -> np.ndarray:
    """(4, 4) OpenGL perspective projection; ``aspect`` = width / height, square pixels."""
    tx = float(tan_half_x)
    ty = tx / float(aspect)
    p = np.zeros((4, 4))
    p[0, 0] = 1.0 / tx
    p[1, 1] = 1.0 / ty
    p[2, 2] = (far + near) / (near - far)
    p[2, 3] = 2.0 * far * near / (near - far)
    p[3, 2] = -1.0
    return p


def depth_range(spheres: list[tuple[np.ndarray, float]], centre: np.ndarray, tan_x: float,
                tan_y: float) -> tuple[float, float]:
    """(near, far) eye depths enclosing bounding spheres (world centre, radius) seen from
    ``centre`` in a view of half-angle tangents ``tan_x``, ``tan_y``: inside the frustum a point at
    distance d has an eye depth between d / √(1 + tan_x² + tan_y²) and d."""
    c = np.asarray(centre, np.float64).reshape(3)
    if not spheres:
        return 0.01, 1.0
    far = max(float(np.linalg.norm(s - c)) + r for s, r in spheres) * 1.01
    near = min(float(np.linalg.norm(s - c)) - r for s, r in spheres) / np.sqrt(1.0 + tan_x**2 + tan_y**2)
    return max(near * 0.99, far * 1e-4), far


def sphere_in_view(centre_eye: np.ndarray, radius: float, tan_x: float, tan_y: float) -> bool:
    """Whether a sphere (eye-space centre) reaches the view frustum |x| ≤ −z·tan_x, |y| ≤ −z·tan_y."""
    x, y, z = centre_eye
    if -z < -radius:
        return False
    for t, a in ((tan_x, x), (tan_y, y)):
        norm = math.sqrt(1.0 + t * t)
        if (-t * z - a) / norm < -radius or (-t * z + a) / norm < -radius:
            return False
    return True


def clip_polygon(points_eye: np.ndarray, tan_x: float, tan_y: float) -> list[np.ndarray]:
    """The part of a convex polygon (eye-space vertices, in order) inside the view frustum
    |x| ≤ −z·tan_x, |y| ≤ −z·tan_y, z < 0 (clipped by each side plane in turn); empty: none."""
    poly = [np.asarray(p, np.float64) for p in points_eye]
    planes = (np.array([-1.0, 0.0, -tan_x]), np.array([1.0, 0.0, -tan_x]), np.array([0.0, -1.0, -tan_y]),
              np.array([0.0, 1.0, -tan_y]), np.array([0.0, 0.0, -1.0]))
    for n in planes:             # inside: n · p ≥ 0
        out = []
        for a, b in zip(poly, poly[1:] + poly[:1]):
            fa, fb = float(n @ a), float(n @ b)
            if fa >= 0.0:
                out.append(a)
            if (fa >= 0.0) != (fb >= 0.0):
                out.append(a + (b - a) * (fa / (fa - fb)))
        poly = out
        if not poly:
            return []
    return poly


def polygon_in_view(points_eye: np.ndarray, tan_x: float, tan_y: float) -> bool:
    """Whether a convex polygon (eye-space vertices, in order) reaches the view frustum."""
    return bool(clip_polygon(points_eye, tan_x, tan_y))


def polygon_window(points_eye: np.ndarray, tan_x: float, tan_y: float, width: int, height: int,
                   margin: float = 2.0) -> tuple[int, int, int, int] | None:
    """(x, y, w, h) window rectangle (GL: y from the bottom) of a width × height view holding what
    it sees of a convex polygon, ``margin`` pixels wider; None: it sees none of it."""
    poly = clip_polygon(points_eye, tan_x, tan_y)
    if not poly:
        return None
    p = np.asarray(poly)
    z = np.maximum(-p[:, 2], 1e-300)
    x = (0.5 + 0.5 * p[:, 0] / (z * tan_x)) * width
    y = (0.5 + 0.5 * p[:, 1] / (z * tan_y)) * height
    x0, x1 = max(0, math.floor(x.min() - margin)), min(int(width), math.ceil(x.max() + margin))
    y0, y1 = max(0, math.floor(y.min() - margin)), min(int(height), math.ceil(y.max() + margin))
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, y0, x1 - x0, y1 - y0


__all__ = ["CUBE_FACES", "FACE_GUARD_PX", "face_size_for", "view_matrix", "projection_matrix", "depth_range",
           "sphere_in_view", "clip_polygon", "polygon_in_view", "polygon_window"]
