"""More points for the user: tracks the keyframe structure left without a point, triangulated
from every frame's final pose (sfm.reconstruct calls it last).

The keyframe bundle adjustment only triangulates tracks seen in two keyframes with enough ray
divergence; tracks that live between keyframes, or whose pieces were cut by the drifting-track
split, get no point although they were tracked over many frames. With every frame's pose known,
each such track is triangulated from all its observations (linear N-view), kept when its rays
diverge by ``MIN_TRIANGULATION_ANGLE_DEG``, every observation sees it in front, and its errors
stay within ``max_point_error_deg`` and ``DENSE_ERROR_FACTOR`` × the reconstruction's median.
The poses are not changed: these points serve the point overlay, the ground plane and the probes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from panocomp.engine.geometry import angular_distance, triangulate_rays

MIN_TRIANGULATION_ANGLE_DEG = 1.0
MIN_OBSERVATIONS = 3
DENSE_ERROR_FACTOR = 3.0
"""A densified point's mean error may be at most this many times the median observation error."""


def densify(frame, track, bearing, rotations, centres, registered, has_point, median_err_deg: float,
            max_err_deg: float):
    """Points (K, 3) and their track ids for tracks without a point."""
    sel = ~has_point[track] & registered[frame]
    fr, tr, b = frame[sel], track[sel], bearing[sel]
    if len(fr) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    uniq, inv, counts = np.unique(tr, return_inverse=True, return_counts=True)
    many = counts[inv] >= MIN_OBSERVATIONS
    fr, tr, b, inv = fr[many], tr[many], b[many], inv[many]
    if len(fr) == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    uniq2, inv2 = np.unique(inv, return_inverse=True)
    tracks = uniq[uniq2]
    dirs = np.einsum("nij,nj->ni", rotations[fr], b)
    cen = centres[fr]
    pts, _ = triangulate_rays(cen, dirs, inv2, len(tracks))
    ok = np.all(np.isfinite(pts), axis=1)
    v = np.where(ok[inv2, None], pts[inv2], 0.0) - cen
    err = np.rad2deg(angular_distance(v, dirs))
    front = np.sum(v * dirs, axis=1) > 0
    n = np.bincount(inv2, minlength=len(tracks)).astype(float)
    worst = np.zeros(len(tracks))
    np.maximum.at(worst, inv2, np.where(front, err, 180.0))
    mean_err = np.bincount(inv2, weights=err, minlength=len(tracks)) / n
    vn = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)
    mean_dir = np.zeros((len(tracks), 3))
    np.add.at(mean_dir, inv2, vn)
    mean_dir /= np.maximum(np.linalg.norm(mean_dir, axis=1, keepdims=True), 1e-300)
    spread = np.zeros(len(tracks))
    np.maximum.at(spread, inv2, angular_distance(vn, mean_dir[inv2]))
    good = (ok & (worst <= max_err_deg) & (mean_err <= DENSE_ERROR_FACTOR * max(median_err_deg, 1e-6))
            & (2 * np.rad2deg(spread) >= MIN_TRIANGULATION_ANGLE_DEG))
    return pts[good], tracks[good]


PAIR_CORNERS_FACTOR = 4
"""Corners looked for in each keyframe: this many times the tracker's feature count."""
PAIR_MIN_ANGLE_DEG = 3.0
PAIR_MAX_ERROR_DEG = 0.08
POLE_LATITUDE_DEG = 60.0


def keyframe_pair_points(grey, keyframes, rotations, centres, registered, small, features: int,
                         downsample: int, win: int = 13, levels: int = 2, stride: int = 1,
                         min_angle_deg: float = PAIR_MIN_ANGLE_DEG, pair_every: int = 2):
    """Structure-only points between consecutive keyframes: many corners of keyframe a found in
    keyframe b by KLT (starting from where the known rotation puts them, forward–backward
    checked) and triangulated from the two known poses, on every ``pair_every``-th pair.
    Nothing here runs per frame.

    Returns points (K, 3) and their colours (K, 3) uint8 (``small``: the colour frames at
    1/``downsample`` of the working size). The two halves, :func:`match_keyframe_pairs` (the
    images) and :func:`triangulate_keyframe_pairs` (the poses), can run apart: the track stage
    matches while the SfM solves, from the rotations the tracks give (sfm.pipeline)."""
    pairs = keyframe_pairs(keyframes, registered, stride, pair_every)
    priors = [rotations[b].T @ rotations[a] for a, b in pairs]
    matches = match_keyframe_pairs(grey, pairs, priors, features, win, levels)
    return triangulate_keyframe_pairs(matches, rotations, centres, small, downsample, min_angle_deg)


def keyframe_pairs(keyframes, registered, stride: int = 1, pair_every: int = 2) -> list[tuple[int, int]]:
    """The (a, b) keyframe pairs :func:`keyframe_pair_points` uses."""
    kf = [int(k) for k in keyframes if registered[int(k)]]
    pairs = list(zip(kf[:-stride], kf[stride:])) if len(kf) > stride else list(zip(kf[:-1], kf[1:]))
    return pairs[::pair_every]          # every other pair: half the cost, most of the coverage


@dataclass
class PairMatch:
    """Corners of keyframe ``a`` found again in keyframe ``b``."""

    a: int
    b: int
    prior: np.ndarray
    """The a-camera → b-camera rotation KLT started from."""
    xa: np.ndarray
    """(K, 2) OpenCV pixel positions in a of the corners that passed the checks."""
    da: np.ndarray
    """(K, 3) their bearings in camera a, and …"""
    db: np.ndarray
    """… in camera b."""


def match_keyframe_pairs(grey, pairs, priors, features: int, win: int = 13, levels: int = 2) -> list[PairMatch]:
    """Corners of each pair's first keyframe tracked into the second by KLT from where the
    ``priors`` (a-camera bearing → b-camera bearing rotations) put them, forward–backward checked
    (OpenCV only: it runs beside the SfM in a thread). Pairs with too few matches are left out."""
    import cv2

    from panocomp.engine.geometry import bearing_to_pixel, pixel_to_bearing

    h, w = grey[0].shape[0], grey[0].shape[1]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
    r0, r1 = int(h * (0.5 - POLE_LATITUDE_DEG / 180.0)), int(h * (0.5 + POLE_LATITUDE_DEG / 180.0))
    mask = np.zeros((h, w), np.uint8)
    mask[r0:r1, win:w - win] = 1
    out = []
    for (a, b), r_ba in zip(pairs, priors):
        img_a, img_b = np.asarray(grey[a]), np.asarray(grey[b])
        c = cv2.goodFeaturesToTrack(img_a, maxCorners=int(PAIR_CORNERS_FACTOR * features), qualityLevel=0.005,
                                    minDistance=3.0, mask=mask, blockSize=5)
        if c is None or len(c) < 8:
            continue
        xa = c.reshape(-1, 2).astype(np.float32)
        da = pixel_to_bearing(xa[:, 0] + 0.5, xa[:, 1] + 0.5, w, h)
        pu, pv = bearing_to_pixel(da @ r_ba.T, w, h)
        start = np.stack([pu - 0.5, pv - 0.5], axis=1).astype(np.float32)
        xb, st, _ = cv2.calcOpticalFlowPyrLK(img_a, img_b, xa, start.copy(), winSize=(win, win), maxLevel=levels,
                                             criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        db_ = pixel_to_bearing(xb[:, 0] + 0.5, xb[:, 1] + 0.5, w, h)
        qu, qv = bearing_to_pixel(db_ @ r_ba, w, h)
        back_start = np.stack([qu - 0.5, qv - 0.5], axis=1).astype(np.float32)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(img_b, img_a, xb, back_start, winSize=(win, win), maxLevel=levels,
                                                criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        ok = (st.reshape(-1) == 1) & (st2.reshape(-1) == 1) & np.all(np.isfinite(xb), axis=1)
        ok &= np.hypot(back[:, 0] - xa[:, 0], back[:, 1] - xa[:, 1]) <= 0.5
        ok &= (xb[:, 1] > 1) & (xb[:, 1] < h - 2) & (xb[:, 0] > 1) & (xb[:, 0] < w - 2)
        if ok.sum() < 8:
            continue
        out.append(PairMatch(a, b, r_ba, xa[ok], da[ok], db_[ok]))
    return out


def triangulate_keyframe_pairs(matches, rotations, centres, small, downsample: int,
                               min_angle_deg: float = PAIR_MIN_ANGLE_DEG):
    """Points (K, 3) and colours (K, 3) uint8 of the matched pairs from the poses (midpoint of
    the two rays; kept in front of both cameras, within ``PAIR_MAX_ERROR_DEG`` of both rays and
    with rays ``min_angle_deg`` apart). Pairs without a baseline give none."""
    pts_all, col_all = [], []
    for m in matches:
        a, b = m.a, m.b
        if np.linalg.norm(centres[b] - centres[a]) <= 0:
            continue
        ra = m.da @ rotations[a].T
        rb = m.db @ rotations[b].T
        ca, cb = centres[a], centres[b]
        # midpoint of the two rays
        t = cb - ca
        bb = np.sum(ra * rb, axis=1)
        den = np.maximum(1.0 - bb * bb, 1e-12)
        d, e = ra @ t, rb @ t
        la, lb = (d - bb * e) / den, (d * bb - e) / den
        p = 0.5 * (ca + la[:, None] * ra + cb + lb[:, None] * rb)
        err = np.maximum(angular_distance(p - ca, ra), angular_distance(p - cb, rb))
        ang = np.rad2deg(np.arccos(np.clip(bb, -1.0, 1.0)))
        good = (la > 0) & (lb > 0) & (np.rad2deg(err) <= PAIR_MAX_ERROR_DEG) & (ang >= min_angle_deg)
        if not good.any():
            continue
        pts_all.append(p[good])
        sx = np.clip((m.xa[good, 0] / downsample).astype(int), 0, small.shape[2] - 1)
        sy = np.clip((m.xa[good, 1] / downsample).astype(int), 0, small.shape[1] - 1)
        col_all.append(small[a, sy, sx])
    if not pts_all:
        return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
    return np.vstack(pts_all), np.vstack(col_all)
