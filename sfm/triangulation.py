"""Triangulation of bearing rays: two-view midpoint (paper Sec. 3.2) and its N-view generalisation."""
from __future__ import annotations

import numpy as np

from panocomp.engine.geometry import chord_error

MIN_RAY_ANGLE = 1e-6
"""Rays closer to parallel than this (radians) meet at infinity: no finite point."""


def midpoint_two_view(b1: np.ndarray, b2: np.ndarray, r: np.ndarray, t: np.ndarray):
    """Midpoint of the closest approach of ray 1 (origin 0, dir b₁) and ray 2 (origin t, dir R b₂).

    Returns points (N,3) in camera-1 coordinates and ``valid``: both depths positive and the rays
    not parallel.
    """
    d1 = b1
    d2 = b2 @ r.T
    b = np.sum(d1 * d2, axis=1)
    d = d1 @ t
    e = d2 @ t
    den = 1.0 - b * b
    par = den < MIN_RAY_ANGLE**2
    den = np.where(par, 1.0, den)
    lam1 = (d - b * e) / den
    lam2 = (d * b - e) / den
    pts = 0.5 * (lam1[:, None] * d1 + t[None, :] + lam2[:, None] * d2)
    valid = ~par & (lam1 > 0) & (lam2 > 0) & np.all(np.isfinite(pts), axis=1)
    return pts, valid


def chord_errors_two_view(points, b1, b2, r, t) -> np.ndarray:
    """Mean over both cameras of the paper's ε_e for points in camera-1 coordinates."""
    e1 = chord_error(points, b1)
    e2 = chord_error((points - t) @ r, b2)
    return 0.5 * (e1 + e2)


def triangulate_rays(centres: np.ndarray, dirs: np.ndarray, point_index: np.ndarray, n_points: int):
    """Least-squares intersection of many rays per point (N-view midpoint), vectorised.

    Minimises Σ‖(I − d dᵀ)(X − c)‖² per point. Returns points (P,3) and the smallest eigenvalue
    of the normal matrix per point (≈ 0 for a single ray or parallel rays: no depth).
    """
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    proj = np.eye(3)[None] - dirs[:, :, None] * dirs[:, None, :]
    a = np.zeros((n_points, 3, 3))
    rhs = np.zeros((n_points, 3))
    np.add.at(a, point_index, proj)
    np.add.at(rhs, point_index, np.einsum("nij,nj->ni", proj, centres))
    w = np.linalg.eigvalsh(a)[:, 0]
    safe = w > 1e-12
    pts = np.full((n_points, 3), np.nan)
    if np.any(safe):
        pts[safe] = np.linalg.solve(a[safe], rhs[safe][..., None])[..., 0]
    return pts, w
