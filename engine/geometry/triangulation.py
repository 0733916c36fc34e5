"""N-view ray intersection: the point closest, in least squares, to rays ``c_i + t d_i``.

One normal-equation build serves the batched SfM triangulation (many points, each seen along a
few rays) and the single points of the light stage (a lamp, a window), which refuse rays too
close to parallel to meet.
"""
from __future__ import annotations

import numpy as np

MAX_CONDITION = 1e6
"""A single point is refused when its normal matrix is worse conditioned than this (near-parallel rays)."""


def _normal_equations(centres: np.ndarray, dirs: np.ndarray, point_index: np.ndarray,
                      n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Per point ``A = Σ (I − d dᵀ)`` (P,3,3) and ``b = Σ (I − d dᵀ) c`` (P,3) of its rays."""
    proj = np.eye(3)[None] - dirs[:, :, None] * dirs[:, None, :]
    a = np.zeros((n_points, 3, 3))
    rhs = np.zeros((n_points, 3))
    np.add.at(a, point_index, proj)
    np.add.at(rhs, point_index, np.einsum("nij,nj->ni", proj, centres))
    return a, rhs


def triangulate_rays(centres: np.ndarray, dirs: np.ndarray, point_index: np.ndarray,
                     n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares intersection of many rays per point (N-view midpoint), vectorised.

    Ray ``k`` (origin ``centres[k]``, direction ``dirs[k]``, normalised here) belongs to point
    ``point_index[k]``. Minimises Σ‖(I − d dᵀ)(X − c)‖² per point. Returns points (P,3) (NaN where
    there is no depth) and the smallest eigenvalue of the normal matrix per point (≈ 0 for a single
    ray or parallel rays).
    """
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    a, rhs = _normal_equations(centres, dirs, point_index, n_points)
    w = np.linalg.eigvalsh(a)[:, 0]
    safe = w > 1e-12
    pts = np.full((n_points, 3), np.nan)
    if np.any(safe):
        pts[safe] = np.linalg.solve(a[safe], rhs[safe][..., None])[..., 0]
    return pts, w


def triangulate_point(centres: np.ndarray, dirs: np.ndarray, max_condition: float = MAX_CONDITION) -> np.ndarray | None:
    """The one point closest to the rays ``c_i + t d_i`` (``dirs`` unit, (N,3)), or None when the
    rays are too close to parallel (condition number of the normal matrix above ``max_condition``)."""
    c = np.asarray(centres, np.float64).reshape(-1, 3)
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    a, rhs = _normal_equations(c, d, np.zeros(len(d), int), 1)
    if np.linalg.cond(a[0]) > max_condition:
        return None
    return np.linalg.solve(a[0], rhs[0])


__all__ = ["MAX_CONDITION", "triangulate_rays", "triangulate_point"]
