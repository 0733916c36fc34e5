"""Umeyama similarity alignment (Sim(3)), how trajectories are compared to ground truth."""
from __future__ import annotations

import numpy as np


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True):
    """``(s, R, t)`` minimising ‖dst − (s·R·src + t)‖² over corresponding rows (N,3).

    Raises ValueError for fewer than 3 points or a degenerate (collinear/coincident) source.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise ValueError("umeyama needs two (N,3) arrays with N ≥ 3")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = np.mean(np.sum(xs**2, axis=1))
    if var_s < 1e-24:
        raise ValueError("umeyama: source points coincide")
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    s_fix = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s_fix[2, 2] = -1
    r = u @ s_fix @ vt
    scale = float(np.trace(np.diag(d) @ s_fix) / var_s) if with_scale else 1.0
    t = mu_d - scale * r @ mu_s
    return scale, r, t
