"""Two-view triangulation of bearing rays: the midpoint (paper Sec. 3.2) and its chord errors. The
N-view generalisation is ``engine.geometry.triangulate_rays``."""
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
