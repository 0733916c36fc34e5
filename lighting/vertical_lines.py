"""Up from vertical lines: the vertical vanishing direction of a few raw frames (straight segments are
great circles; vertical ones all pass through the zenith), in the world of their camera rotations.
Whether up is taken from it: lighting.levelling."""
from __future__ import annotations

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import pixel_to_bearing

from .stabilise import checked_rotations, mean_camera_up, unit_vector

#: Up candidates from vertical lines must lie within this angle of the initial guess.
MAX_UP_CORRECTION_DEG = 30.0


def _segments(grey: np.ndarray, min_len: float) -> np.ndarray:
    """(K, 4) line segments x1 y1 x2 y2 (OpenCV pixel-centre coordinates)."""
    import cv2

    try:
        fld = cv2.ximgproc.createFastLineDetector(int(min_len), 1.414, 50, 50, 3, True)
        seg = fld.detect(grey)
    except AttributeError:
        seg = cv2.createLineSegmentDetector().detect(grey)[0]
    if seg is None:
        return np.zeros((0, 4))
    return np.asarray(seg, np.float64).reshape(-1, 4)


def line_normals(frame: np.ndarray, min_len_frac: float = 0.02, max_curve_deg: float = 0.5):
    """Great-circle normals (K, 3) and weights (K,) of straight-line segments of one raw frame.

    A straight 3-D line projects to a great circle; its normal ``n = b₁ × b₂`` (camera frame) is
    perpendicular to the line's direction. Segments whose midpoint leaves the great circle by
    more than ``max_curve_deg`` are dropped (not a line, or too long for the local approximation).
    """
    import cv2

    img = np.asarray(frame)
    grey = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    h, w = grey.shape
    seg = _segments(np.ascontiguousarray(grey), max(8.0, min_len_frac * w))
    if len(seg) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    u1, v1, u2, v2 = (seg[:, k] + 0.5 for k in range(4))
    b1 = pixel_to_bearing(u1, v1, w, h)
    b2 = pixel_to_bearing(u2, v2, w, h)
    bm = pixel_to_bearing(0.5 * (u1 + u2), 0.5 * (v1 + v2), w, h)
    n = np.cross(b1, b2)
    length = np.linalg.norm(n, axis=1)
    ok = length > np.sin(np.deg2rad(0.5))
    n = n[ok] / length[ok, None]
    bm = bm[ok]
    # a segment across the seam has wrapped endpoints: its midpoint is on the far side, drop it
    ok2 = np.abs(np.sum(n * bm, axis=1)) < np.sin(np.deg2rad(max_curve_deg))
    return n[ok2], np.arcsin(np.clip(length[ok][ok2], 0.0, 1.0))


def up_from_vertical_lines(frames, camera_rotations, up_guess=None, seed: int = 0,
                           inlier_deg: float = 1.0) -> tuple[np.ndarray, dict]:
    """The vertical vanishing direction (world frame of ``camera_rotations``) from line segments.

    Normals of every segment are rotated to the world (``n_w = R_wc n``); vertical lines (and
    great circles through the zenith) satisfy ``n_w · up = 0``. RANSAC over pairs (``up ∝ n₁ × n₂``)
    within ``MAX_UP_CORRECTION_DEG`` of ``up_guess``, then a weighted least-squares refit (smallest
    eigenvector of Σ w n nᵀ over the inliers). Raises InputError when too few lines are found.
    """
    rots = checked_rotations(camera_rotations)
    guess = mean_camera_up(rots) if up_guess is None else unit_vector(up_guess, "up guess")
    normals, weights = [], []
    for frame, r in zip(frames, rots):
        n, wgt = line_normals(frame)
        if len(n):
            normals.append(n @ r.T)
            weights.append(wgt)
    if not normals:
        raise InputError("no straight lines found to level the horizon")
    n = np.concatenate(normals)
    wgt = np.concatenate(weights)
    near_vertical = np.abs(n @ guess) < np.sin(np.deg2rad(MAX_UP_CORRECTION_DEG + 5))
    n, wgt = n[near_vertical], wgt[near_vertical]
    if len(n) < 8:
        raise InputError(f"only {len(n)} near-vertical lines found: too few to level the horizon")
    rng = np.random.default_rng(seed)
    pairs = rng.integers(0, len(n), (min(2000, 4 * len(n) ** 2), 2))
    cand = np.cross(n[pairs[:, 0]], n[pairs[:, 1]])
    norm = np.linalg.norm(cand, axis=1)
    cand = cand[norm > 0.05] / norm[norm > 0.05, None]
    cand *= np.sign(cand @ guess)[:, None]
    cand = cand[cand @ guess > np.cos(np.deg2rad(MAX_UP_CORRECTION_DEG))]
    if len(cand) == 0:
        raise InputError("the lines found do not agree on a vertical direction")
    thr = np.sin(np.deg2rad(inlier_deg))
    score = (np.abs(cand @ n.T) < thr).astype(np.float64) @ wgt
    best = cand[int(np.argmax(score))]
    inl = np.abs(n @ best) < thr
    for _ in range(3):
        m = (n[inl] * wgt[inl, None]).T @ n[inl]
        vals, vecs = np.linalg.eigh(m)
        best = vecs[:, 0] * np.sign(vecs[:, 0] @ guess)
        inl = np.abs(n @ best) < thr
    info = {"lines": int(len(n)), "inliers": int(inl.sum()),
            "inlier_weight_fraction": float(wgt[inl].sum() / wgt.sum())}
    if inl.sum() < 6:
        raise InputError(f"only {int(inl.sum())} lines agree on a vertical direction: too few")
    return best, info


__all__ = ["MAX_UP_CORRECTION_DEG", "line_normals", "up_from_vertical_lines"]
