"""Refining tracked observations at the video's own resolution (tracking stays at working width).

The tracker works on frames area-averaged to the working width, where one pixel of 1920-px
footage is a quarter pixel: its positions carry that coarseness. Here every kept full-size frame's
observations are refined by one KLT call per reference frame (OpenCV, a shallow pyramid, starting
from the scaled working-resolution position): each track is defined by its patch at a reference
observation, re-anchored every ``full_res_anchor_age`` frames like the tracker's templates, so the
refined observations of one track name one point and nothing slides. A refinement that moves
further than ``full_res_max_shift_px`` (working pixels) from the tracker's position, or fails,
keeps the tracker's position and re-anchors the track there. Features near the poles (where
translation-only KLT on the equirect is biased) keep the tracker's positions.
"""
from __future__ import annotations

import math
import time

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from panocomp.engine.geometry import bearing_to_pixel, pixel_to_bearing

from .params import TrackingParams
from .tracks import Tracks

POLE_LATITUDE_DEG = 60.0


def _rotation(b_from: np.ndarray, b_to: np.ndarray) -> np.ndarray:
    """Robust rotation R with b_to ≈ R·b_from (Kabsch, two reweightings)."""
    keep = np.ones(len(b_from), bool)
    r = np.eye(3)
    for _ in range(3):
        if keep.sum() < 3:
            break
        m = b_to[keep].T @ b_from[keep]
        uu, _, vt = np.linalg.svd(m)
        r = uu @ np.diag([1.0, 1.0, np.sign(np.linalg.det(uu @ vt))]) @ vt
        res = np.linalg.norm(b_to - b_from @ r.T, axis=1)
        keep = res <= max(3.0 * float(np.median(res)), 1e-4)
    return r


def _ref_map(uc, vc, r_rc, fw, fh):
    """Local affine map (2×2 per point) from current-frame pixels around (uc, vc) to reference-frame
    pixels under the rotation ``r_rc`` (reference bearing = r_rc · current bearing)."""
    uu = np.concatenate([uc + 1.0, uc - 1.0, uc, uc])
    vv = np.concatenate([vc, vc, vc + 1.0, vc - 1.0])
    pu, pv = bearing_to_pixel(pixel_to_bearing(np.mod(uu, fw), vv, fw, fh) @ r_rc.T, fw, fh)
    n = len(uc)
    pu, pv = pu.reshape(4, n), pv.reshape(4, n)
    du = lambda a, b: np.mod(a - b + fw / 2, fw) - fw / 2   # noqa: E731
    return 0.5 * du(pu[0], pu[1]), 0.5 * du(pu[2], pu[3]), 0.5 * (pv[0] - pv[1]), 0.5 * (pv[2] - pv[3])


def _refine_group(ref_img, cur_img, ref_x, x, jac, win, crit, min_eig):
    """KLT of rotation-warped reference tiles (centred on the references) against tiles of the
    current image around the predictions: one OpenCV call on two tile mosaics."""
    n = len(x)
    s = win + 8
    half = s // 2
    o = np.arange(s, dtype=np.float32) - half
    j00, j01, j10, j11 = (a.astype(np.float32) for a in jac)
    mx = ((ref_x[:, 0, None] + j01[:, None] * o)[:, :, None] + (j00[:, None] * o)[:, None, :]).reshape(n, s * s)
    my = ((ref_x[:, 1, None] + j11[:, None] * o)[:, :, None] + (j10[:, None] * o)[:, None, :]).reshape(n, s * s)
    tiles_t = cv2.remap(ref_img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(n, s, s)
    ox = np.clip(np.rint(x[:, 0]).astype(np.int64) - half, 0, cur_img.shape[1] - s)
    oy = np.clip(np.rint(x[:, 1]).astype(np.int64) - half, 0, cur_img.shape[0] - s)
    tiles_c = sliding_window_view(cur_img, (s, s))[oy, ox]
    cols = min(n, 64)
    rows = -(-n // cols)

    def mosaic(t):
        m = np.zeros((rows * cols, s, s), np.uint8)
        m[:n] = t
        return np.ascontiguousarray(m.reshape(rows, cols, s, s).transpose(0, 2, 1, 3).reshape(rows * s, cols * s))

    slot = np.arange(n)
    tx, ty = (slot % cols) * s, (slot // cols) * s
    centre = np.stack([tx + half, ty + half], axis=1).astype(np.float32)
    start = np.stack([tx + (x[:, 0] - ox), ty + (x[:, 1] - oy)], axis=1).astype(np.float32)
    out, st, err = cv2.calcOpticalFlowPyrLK(mosaic(tiles_t), mosaic(tiles_c), centre, start, winSize=(win, win),
                                            maxLevel=0, criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                            minEigThreshold=min_eig)
    out = out.reshape(-1, 2)
    pos = np.stack([out[:, 0] - tx + ox, out[:, 1] - ty + oy], axis=1).astype(np.float32)
    return pos, st.reshape(-1) == 1, err.reshape(-1)


def refine_full_resolution(tracks: Tracks, full: list, params: TrackingParams) -> tuple[Tracks, dict]:
    """``tracks`` with observations in frames that have a full-size image (``full[f]``, (H, W)
    uint8 or None) refined there; positions stay in working pixels (float)."""
    t0 = time.perf_counter()
    report = {"frames": 0, "refined": 0, "kept": 0, "time_s": 0.0}
    frames = [f for f in range(min(len(full), tracks.n_frames)) if full[f] is not None]
    if not frames or len(tracks) == 0:
        return tracks, report
    fh, fw = full[frames[0]].shape[:2]
    scale = fw / tracks.width
    win = int(params.full_res_win_size)
    margin = win + 16
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, params.lk_max_iterations, params.lk_epsilon)
    u, v = tracks.u.copy(), tracks.v.copy()
    bearings = tracks.bearings()
    starts = np.searchsorted(tracks.frame, np.arange(tracks.n_frames + 1))
    ref_frame = np.full(tracks.n_tracks, -1, np.int64)
    ref_x = np.zeros((tracks.n_tracks, 2), np.float32)      # padded full-size OpenCV coordinates
    ref_obs = np.zeros(tracks.n_tracks, np.int64)            # the reference observation (bearings)
    offset = np.zeros((tracks.n_tracks, 2), np.float32)     # last refined − tracker position
    padded: dict[int, np.ndarray] = {}
    lat_ok_v = (tracks.height * (0.5 - POLE_LATITUDE_DEG / 180.0), tracks.height * (0.5 + POLE_LATITUDE_DEG / 180.0))
    max_shift = params.full_res_max_shift_px * scale
    for f in frames:
        padded[f] = cv2.copyMakeBorder(full[f], 0, 0, margin, margin, cv2.BORDER_WRAP)
        s = slice(starts[f], starts[f + 1])
        tr = tracks.track[s].astype(np.int64)
        x = np.stack([u[s] * scale - 0.5 + margin, v[s] * scale - 0.5], axis=1).astype(np.float32)
        usable = (v[s] > lat_ok_v[0]) & (v[s] < lat_ok_v[1])
        has_ref = usable & (ref_frame[tr] >= 0)
        refined = x.copy()
        good = np.zeros(len(tr), bool)
        for r in np.unique(ref_frame[tr[has_ref]]).tolist():
            if r not in padded:
                padded[r] = cv2.copyMakeBorder(full[r], 0, 0, margin, margin, cv2.BORDER_WRAP)
            g = np.flatnonzero(has_ref & (ref_frame[tr] == r))
            if len(g) < 3:
                continue
            r_rc = _rotation(bearings[starts[f] + g], bearings[ref_obs[tr[g]]])
            jac = _ref_map(u[s][g] * scale, v[s][g] * scale, r_rc, fw, fh)
            pos, st, err = _refine_group(padded[r], padded[f], ref_x[tr[g]], x[g], jac, win, crit,
                                         params.lk_min_eigen)
            shift = np.hypot(pos[:, 0] - x[g, 0], pos[:, 1] - x[g, 1])
            ok = st & (err <= params.template_max_error) & (shift <= max_shift) & np.all(np.isfinite(pos), axis=1)
            refined[g[ok]] = pos[ok]
            good[g[ok]] = True
        # where refinement failed: the tracker's position plus the track's last refined offset
        # (the two definitions of a point differ by the tracker's slowly varying error)
        refined[~good] = x[~good] + offset[tr[~good]]
        offset[tr[good]] = refined[good] - x[good]
        good_or_offset = good | (ref_frame[tr] >= 0)
        uu = np.mod((refined[:, 0] + 0.5 - margin) / scale, tracks.width)
        vv = (refined[:, 1] + 0.5) / scale
        u[s] = np.where(good_or_offset, uu, u[s])
        v[s] = np.clip(np.where(good_or_offset, vv, v[s]), 0.0, tracks.height)
        report["refined"] += int(good.sum())
        report["kept"] += int(len(tr) - good.sum())
        # (re-)anchor: new tracks, failed refinements, old references
        age = f - ref_frame[tr]
        anchor = usable & ((ref_frame[tr] < 0) | (good & (age >= params.full_res_anchor_age))
                           | (has_ref & ~good & (age >= 2 * params.full_res_anchor_age)))
        ref_frame[tr[anchor]] = f
        ref_x[tr[anchor]] = refined[anchor]
        ref_obs[tr[anchor]] = starts[f] + np.flatnonzero(anchor)
        live_refs = set(np.unique(ref_frame[tr[ref_frame[tr] >= 0]]).tolist())
        for k in [k for k in padded if k not in live_refs and k != f]:
            del padded[k]
    report["frames"] = len(frames)
    report["time_s"] = round(time.perf_counter() - t0, 4)
    out = Tracks(tracks.frame, tracks.track, u, v, tracks.width, tracks.height, tracks.n_frames, tracks.n_tracks,
                 tracks.detected_frame, tracks.breaks)
    return out, report


def full_every(n_frames: int, width: int, height: int, budget_mb: float) -> int:
    """Keep every k-th full-size frame so that the kept grey frames fit ``budget_mb``."""
    per = width * height / 1e6
    return max(1, math.ceil(n_frames * per / max(budget_mb, 1e-6)))
