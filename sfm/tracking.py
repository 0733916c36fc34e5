"""360° KLT feature tracking on equirectangular video (the paper's Sec. 3.1, improved).

Per frame, all points at once (no Python loop over points; loops over frames, the two views and
anchor images only):

* **Detection** — Shi–Tomasi corners (``cv2.goodFeaturesToTrack``) with a minimum distance; new
  corners are only looked for outside discs around the live points, so replenishing keeps the
  count up without duplicates. Near the poles detection happens in the rotated view (below).
* **Frame to frame** — pyramidal KLT (``cv2.calcOpticalFlowPyrLK``) from where the estimated
  camera rotation moves each point (constant angular velocity; the rotation is re-estimated every
  frame from the tracks by a robust fit of bearings, Kabsch).
* **Templates** (the paper's change 2: no sliding) — the prediction is refined against the
  feature's template, the patch where it was (re-)anchored (:mod:`sfm.template_refinement`). A
  template is re-anchored after ``max_template_age`` frames or when it no longer matches (error,
  disagreement with the frame-to-frame prediction); the point then continues from the prediction.
* **Seam** (change 1) — KLT runs on images padded left and right by
  ``margin = lk_win_size · 2^lk_levels`` wrapped columns; u is wrapped back into ``[0, W)``.
* **Forward–backward check** (change 4) — every step is tracked back to the previous frame
  (starting from the rotation prior, never from the forward result); a round trip missing by
  more than ``fb_max_error_px`` ends the track, as do KLT failures and errors above
  ``lk_max_error``. A step in which most tracks fail is a cut: all tracks end there.
* **Poles** — a second view of every frame, rotated 90° about the camera x axis
  (:mod:`sfm.sphere_views`; zenith and nadir on its equator), is used for points with
  ``|latitude| > pole_latitude_deg`` (hysteresis ``pole_hysteresis_deg``): positions are
  converted through bearings, tracked there, converted back; templates carry over between the
  views through the warp.
* **Backward pass** (change 3) — afterwards the frames are walked in reverse and every track is
  extended before the frame where it was detected, with the same checks, from its first
  appearance's template. An extension stops within ``duplicate_distance_px`` of another track's
  observation in the same frame (no duplicate tracks), and never crosses a cut.

Memory: the whole working-resolution video is held in memory as grey frames (``track_frames``
takes a sequence; RGB input is converted to one ``(N, H, W)`` uint8 array once): 750 frames of
1024×512 are 390 MB. The tracker keeps the padded images (both views) of the live anchor frames:
at most ``2·max_template_age`` images of ``(W + 2·margin) × H`` bytes (40 MB at 1024×512).

Coordinates follow docs/conventions.md: our pixel centres are at ``i + 0.5``, OpenCV's at ``i``
(``x_cv = u − 0.5``, plus the padding margin). Pixel ↔ bearing goes through ``engine.geometry``.

Quick timing (not a test): ``python bench/tracking.py [--width 1024] [--frames 60]``.
"""
from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np
from scipy.spatial import cKDTree

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import pixel_to_bearing
from panocomp.engine.progress import Progress, report

from .klt import Klt
from .live_points import LivePoints
from .reacquire import Reacquirer
from .params import TrackingParams
from .sphere_views import EQUIRECT, ROTATED, SphereViews, ViewImages, wrap_half
from .template_refinement import TemplateRefiner
from .tracks import Tracks

__all__ = ["track_frames"]


# --------------------------------------------------------------------------------------------
# input
# --------------------------------------------------------------------------------------------

def _grey_frames(frames) -> tuple[Sequence[np.ndarray] | np.ndarray, int, int, int]:
    """(N, H, W) uint8 frames (a view when already grey), and N, H, W. RGB is converted once.

    A frame source that is not an array but has an (N, H, W) ``shape``, a uint8 ``dtype`` and
    ``frames[i]`` (e.g. :class:`sfm.decoding.DecodingFrames`, still being decoded) is used as is:
    the forward pass only asks for frames it has reached."""
    if not isinstance(frames, np.ndarray) and len(getattr(frames, "shape", ())) == 3 \
            and getattr(frames, "dtype", None) == np.uint8:
        return frames, *frames.shape
    if isinstance(frames, np.ndarray):
        arr = frames
        if arr.dtype != np.uint8:
            raise InputError(f"frames must be uint8, got {arr.dtype}")
        if arr.ndim == 4 and arr.shape[3] == 1:
            arr = arr[..., 0]
        if arr.ndim == 3:
            return arr, arr.shape[0], arr.shape[1], arr.shape[2]
        if arr.ndim == 4 and arr.shape[3] == 3:
            n, h, w = arr.shape[:3]
            grey = np.empty((n, h, w), np.uint8)
            for i in range(n):
                cv2.cvtColor(np.ascontiguousarray(arr[i]), cv2.COLOR_RGB2GRAY, dst=grey[i])
            return grey, n, h, w
        raise InputError(f"frames must be (N, H, W) grey or (N, H, W, 3) RGB, got shape {arr.shape}")
    frames = list(frames)
    n = len(frames)
    if n == 0:
        return np.zeros((0, 0, 0), np.uint8), 0, 0, 0
    first = np.asarray(frames[0])
    if first.ndim not in (2, 3):
        raise InputError(f"frame 0 must be (H, W) or (H, W, 3), got shape {first.shape}")
    h, w = first.shape[:2]
    grey = np.empty((n, h, w), np.uint8)
    for i, f in enumerate(frames):
        f = np.asarray(f)
        if f.dtype != np.uint8:
            raise InputError(f"frame {i} must be uint8, got {f.dtype}")
        if f.shape[:2] != (h, w):
            raise InputError(f"frame {i} has size {f.shape[1]}×{f.shape[0]}, frame 0 {w}×{h}")
        if f.ndim == 3 and f.shape[2] == 1:
            f = f[..., 0]
        if f.ndim == 2:
            grey[i] = f
        elif f.ndim == 3 and f.shape[2] == 3:
            cv2.cvtColor(np.ascontiguousarray(f), cv2.COLOR_RGB2GRAY, dst=grey[i])
        else:
            raise InputError(f"frame {i} must be (H, W) or (H, W, 3), got shape {f.shape}")
    return grey, n, h, w


def _check_mask(mask, h: int, w: int) -> np.ndarray | None:
    if mask is None:
        return None
    mask = np.asarray(mask)
    if mask.ndim == 3 and mask.shape[2] == 1:
        mask = mask[..., 0]
    if mask.shape != (h, w):
        raise InputError(f"mask must be {h}×{w} (H×W) like the frames, got shape {mask.shape}")
    if mask.dtype.kind not in "biuf":
        raise InputError(f"mask must be boolean or numeric, got {mask.dtype}")
    return np.ascontiguousarray(mask != 0)


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R minimising Σ‖R a_i − b_i‖² (unit bearings, rows): Kabsch, one 3×3 SVD
    (``Rotation.align_vectors`` gives the same to 1e-15, at five times the cost a call)."""
    u, _, vt = np.linalg.svd(b.T @ a)
    if np.linalg.det(u @ vt) < 0:
        u[:, 2] = -u[:, 2]
    return u @ vt


# --------------------------------------------------------------------------------------------
# the tracker
# --------------------------------------------------------------------------------------------

class _Tracker:
    def __init__(self, grey, n: int, h: int, w: int, params: TrackingParams, mask):
        self.params = params
        self.n_frames, self.h, self.w = n, h, w
        self.views = SphereViews(w, h, params, mask)
        self.images = ViewImages(grey, self.views)
        self.margin = self.views.margin
        self.max_features = params.features_for(w, h)
        self.klt = Klt(params)
        self.klt_window = (params.lk_win_size, params.lk_win_size)
        self.pole_latitude = math.radians(params.pole_latitude_deg)
        self.pole_return_latitude = math.radians(params.pole_latitude_deg - params.pole_hysteresis_deg)
        r = int(math.ceil(params.min_distance_px))
        self.occupied_disc = (cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                              if r > 0 else None)
        dup = params.min_distance_px if params.duplicate_distance_px is None else params.duplicate_distance_px
        self.duplicate_chord = 2.0 * math.sin(0.5 * dup * 2.0 * math.pi / w)
        # a position may be at most this far outside [0, W) in the padded image
        self.max_overhang = self.margin - params.lk_win_size
        # orientation of every frame relative to frame 0: frame-f bearing = G[f] · frame-0 bearing
        self.frame_rotations = np.repeat(np.eye(3)[None], max(n, 1), axis=0)
        self.refiner = TemplateRefiner(params, self.views, self.images, self.frame_rotations, self.klt)
        # per-track bookkeeping (grows)
        self.next_track_id = 0
        self.detected_frame: list[np.ndarray] = []
        self.detected_u: list[np.ndarray] = []
        self.detected_v: list[np.ndarray] = []
        # observations per frame: (track id, u, v) in frame pixels
        self.forward_obs: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * n
        self.backward_obs: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * n
        self._frame_positions = (np.zeros(0), np.zeros(0))   # of the live points, after advance
        self.cuts: set[int] = set()   # frames c whose forward step (c−1 → c) was a cut
        self.reacquirer = Reacquirer(self, params)

    # --- helpers ---------------------------------------------------------------------------
    def _predict(self, u, v, view: int, r):
        """Where a frame rotation ``r`` moves points of ``view`` (unwrapped near u)."""
        if not self.params.rotation_prior:
            return np.asarray(u, np.float64), np.asarray(v, np.float64)
        to_frame = self.views.view_to_frame[view]
        pu, pv = self.views.move(np.mod(u, self.w), v, to_frame.T @ r @ to_frame)
        return u + wrap_half(pu - u, self.w), pv

    def _cv(self, u, v):
        return np.stack([np.asarray(u) - 0.5 + self.margin, np.asarray(v) - 0.5], axis=1).astype(np.float32)

    def _estimate_rotation(self, live: LivePoints, x1, ok, fallback):
        """Robust rotation taking frame-p bearings to frame-c bearings from the KLT steps."""
        if ok.sum() < 8:
            return fallback
        dp = self.views.frame_bearings(live.u[ok], live.v[ok], live.view[ok])
        dc = self.views.frame_bearings(x1[ok, 0] + 0.5 - self.margin, x1[ok, 1] + 0.5, live.view[ok])
        px = 2.0 * math.pi / self.w
        r = _align(dp, dc)
        for _ in range(3):
            res = np.linalg.norm(dc - dp @ r.T, axis=1)
            inl = res <= max(3.0 * float(np.median(res)), 0.5 * px)
            if inl.sum() < 8:
                return fallback
            r = _align(dp[inl], dc[inl])
        # a rotation most points disagree with (a cut, a glitch) is no estimate
        res = np.linalg.norm(dc - dp @ r.T, axis=1)
        if np.mean(res <= self.params.fb_max_error_px * px) < 0.5:
            return fallback
        return r

    # --- one step --------------------------------------------------------------------------
    def advance(self, live: LivePoints, p: int, c: int, r_pc: np.ndarray, estimate: bool) -> np.ndarray:
        """Track the live points from frame p to the adjacent frame c; drop those that fail.

        ``r_pc`` (frame-p bearing → frame-c bearing) is the prior; with ``estimate`` it is
        re-estimated from the tracks and ``G[c]`` set. Returns the rotation used.
        """
        prm, m, w, h = self.params, self.margin, self.w, self.h
        if len(live) == 0:
            if estimate:
                self.frame_rotations[c] = r_pc @ self.frame_rotations[p]
            return r_pc
        n = len(live)
        ok = np.zeros(n, bool)
        x0 = self._cv(live.u, live.v)
        x1 = np.zeros((n, 2), np.float32)
        groups = [(view, np.flatnonzero(live.view == view)) for view in (EQUIRECT, ROTATED)]
        groups = [(view, idx) for view, idx in groups if idx.size]
        # 1. frame to frame (pyramidal), starting from the rotation prior
        for view, idx in groups:
            gu, gv = self._predict(live.u[idx], live.v[idx], view, r_pc)
            x, st, err = self.klt(self.images.get(p, view), self.images.get(c, view), x0[idx],
                                  self._cv(gu, gv), prm.lk_levels, self.klt_window)
            ok[idx] = st & (err <= prm.lk_max_error)
            x1[idx] = x
        # 2. camera rotation between the frames (prior for the next step, template warps)
        prior = r_pc
        if estimate:
            r_pc = self._estimate_rotation(live, x1, ok, r_pc)
            self.frame_rotations[c] = r_pc @ self.frame_rotations[p]
        # 3. refinement against each feature's template (warped by the rotation), one KLT call
        sel = ok & ~live.needs_anchor
        if sel.any():
            self.refiner.refine(live, np.flatnonzero(sel), x1, c)
        # 4. forward–backward check, back to frame p from the rotation *prior* (not the estimate
        #    made from these very forward results: that would steer the way back to the start)
        #    (only for the points still alive: KLT treats every point on its own)
        r_cp = prior.T
        for view, idx in groups:
            idx = idx[ok[idx]]
            if idx.size == 0:
                continue
            u1 = x1[idx, 0].astype(np.float64) + 0.5 - m
            v1 = x1[idx, 1].astype(np.float64) + 0.5
            gu, gv = self._predict(u1, v1, view, r_cp)
            back, st, _ = self.klt(self.images.get(c, view), self.images.get(p, view), x1[idx],
                                   self._cv(gu, gv), prm.lk_levels, self.klt_window)
            fb = np.hypot(back[:, 0] - x0[idx, 0], back[:, 1] - x0[idx, 1])
            ok[idx] &= st & (fb <= prm.fb_max_error_px)
        if estimate and n >= prm.cut_min_tracks and ok.mean() < 1.0 - prm.cut_fraction:
            ok[:] = False          # a cut: the few survivors are coincidences
            self.cuts.add(c)
        u = x1[:, 0].astype(np.float64) + 0.5 - m
        v = x1[:, 1].astype(np.float64) + 0.5
        ok &= np.isfinite(u) & np.isfinite(v)
        ok &= (v >= prm.border_px) & (v <= h - prm.border_px)
        ok &= (u > -self.max_overhang) & (u < w + self.max_overhang)
        u = np.mod(np.where(np.isfinite(u), u, 0.0), w)
        live.u = np.where(u >= w, 0.0, u)
        live.v = v
        live.keep(ok)
        if len(live) == 0:
            self._frame_positions = (np.zeros(0), np.zeros(0))
            return r_pc
        # 5. frame coordinates, pole switching (with hysteresis), mask
        uf, vf = self.views.to_frame(live.u, live.v, live.view)
        lat = np.abs(self.views.latitude(uf, vf))
        live.abs_latitude = lat
        to_rot = (live.view == EQUIRECT) & (lat > self.pole_latitude)
        to_eq = (live.view == ROTATED) & (lat < self.pole_return_latitude)
        if to_rot.any():
            live.u[to_rot], live.v[to_rot] = self.views.convert(uf[to_rot], vf[to_rot], EQUIRECT, ROTATED)
            live.view[to_rot] = ROTATED
        if to_eq.any():
            live.u[to_eq], live.v[to_eq] = uf[to_eq], vf[to_eq]
            live.view[to_eq] = EQUIRECT
        if not prm.warp_templates:
            live.needs_anchor |= to_rot | to_eq   # an unwarped template is useless in the other view
        keep = self.views.usable_at(uf, vf)
        live.keep(keep)
        self._frame_positions = (uf[keep], vf[keep])
        return r_pc

    # --- detection -------------------------------------------------------------------------
    def detect(self, live: LivePoints, c: int) -> None:
        prm, m, w = self.params, self.margin, self.w
        for view in (EQUIRECT, ROTATED):
            region_of = (live.abs_latitude > self.pole_latitude).astype(np.int8)
            target = int(round(self.max_features * self.views.area_share[view]))
            need = target - int(np.sum(region_of == view))
            r0, r1 = self.views.detection_rows[view]
            if need < prm.min_new_features or r1 <= r0:
                continue
            b = prm.block_size + 2
            img = np.ascontiguousarray(self.images.get(c, view)[r0:r1, m - b:m + w + b])
            allowed = np.zeros(img.shape, np.uint8)
            allowed[:, b:b + w] = self.views.detection_region[view][r0:r1]
            if len(live) and self.occupied_disc is not None:
                uf, vf = self.views.to_frame(live.u, live.v, live.view)
                pu, pv = self.views.convert(uf, vf, EQUIRECT, view)
                occ = np.zeros(img.shape, np.uint8)
                row = np.floor(pv).astype(np.int64) - r0
                col = np.floor(pu).astype(np.int64) + b
                for shift in (0, -w, w):   # discs wrap at the seam
                    cc = col + shift
                    sel = (row >= 0) & (row < occ.shape[0]) & (cc >= 0) & (cc < occ.shape[1])
                    occ[row[sel], cc[sel]] = 1
                occ = cv2.dilate(occ, self.occupied_disc)
                allowed[occ > 0] = 0
            if not allowed.any():
                continue
            pts = cv2.goodFeaturesToTrack(img, maxCorners=int(need), qualityLevel=prm.quality_level,
                                          minDistance=float(prm.min_distance_px), mask=allowed,
                                          blockSize=prm.block_size, useHarrisDetector=False)
            if pts is None or len(pts) == 0:
                continue
            pts = pts.reshape(-1, 2).astype(np.float64)
            u = np.mod(pts[:, 0] - b + 0.5, w)
            v = pts[:, 1] + r0 + 0.5
            u, v = self._drop_seam_pairs(u, v)
            fu, fv = self.views.convert(u, v, view, EQUIRECT)
            keep = self.views.usable_at(fu, fv)
            u, v, fu, fv = u[keep], v[keep], fu[keep], fv[keep]
            if u.size == 0:
                continue
            tid = np.arange(self.next_track_id, self.next_track_id + u.size, dtype=np.int64)
            self.next_track_id += u.size
            live.add(tid, view, u, v, c, np.abs(self.views.latitude(fu, fv)))
            self.detected_frame.append(np.full(u.size, c, np.int64))
            self.detected_u.append(fu)
            self.detected_v.append(fv)
            self._record(self.forward_obs, c, tid, fu, fv)

    def _drop_seam_pairs(self, u, v):
        """goodFeaturesToTrack's min distance does not see across the seam: enforce it there.
        Corners come strongest first, so the later one of a close pair is dropped."""
        d = self.params.min_distance_px
        if d <= 0 or u.size < 2:
            return u, v
        near_l = np.flatnonzero(u < d)
        near_r = np.flatnonzero(u > self.w - d)
        if near_l.size == 0 or near_r.size == 0:
            return u, v
        du = u[near_l][:, None] + self.w - u[near_r][None, :]
        dv = v[near_l][:, None] - v[near_r][None, :]
        li, ri = np.nonzero(np.hypot(du, dv) < d)
        keep = np.ones(u.size, bool)
        keep[np.maximum(near_l[li], near_r[ri])] = False
        return u[keep], v[keep]

    @staticmethod
    def _record(store, f, tid, u, v) -> None:
        if np.size(tid) == 0:
            return
        old = store[f]
        new = (np.asarray(tid, np.int64), np.asarray(u, np.float64), np.asarray(v, np.float64))
        store[f] = new if old is None else tuple(np.concatenate([a, b]) for a, b in zip(old, new))

    def _retain(self, live: LivePoints, frames) -> None:
        keys = {(f, view) for f in frames for view in (EQUIRECT, ROTATED)}
        keys |= {(int(a), int(view)) for a, view in
                 set(zip(live.anchor_frame.tolist(), live.anchor_view.tolist()))}
        self.images.retain(keys)

    # --- passes ----------------------------------------------------------------------------
    def forward(self, progress, total) -> None:
        prm, n = self.params, self.n_frames
        live = LivePoints()
        last_detect = last_anchor = 0
        self.detect(live, 0)
        report(progress, 1, total, f"tracking forward: frame 1/{n}, {len(live)} features")
        r_pc = np.eye(3)
        for c in range(1, n):
            snapshot = live.copy() if prm.reacquire else None
            r_pc = self.advance(live, c - 1, c, r_pc, estimate=True)
            if prm.reacquire:
                if c in self.cuts:
                    self.reacquirer.suspend(snapshot, c - 1, c)
                if self.reacquirer.try_revive(live, c):
                    self._frame_positions = self.views.to_frame(live.u, live.v, live.view)
                    r_pc = np.eye(3)
            if len(live):
                self._record(self.forward_obs, c, live.track_id, *self._frame_positions)
            low = len(live) < prm.replenish_below * self.max_features
            detect = (c - last_detect >= prm.replenish_every) or low
            if detect or c - last_anchor >= prm.anchor_every:
                live.reanchor(c, prm.max_template_age)
                last_anchor = c
            if detect:
                self.detect(live, c)
                last_detect = c
            self._retain(live, (c,) + self.reacquirer.needed_frames())
            report(progress, c + 1, total, f"tracking forward: frame {c + 1}/{n}, "
                                           f"{len(live)} features")

    def backward(self, progress, done, total) -> None:
        prm, n = self.params, self.n_frames
        if n < 2 or self.next_track_id == 0:
            report(progress, total, total, "tracking backward: nothing to extend")
            return
        det_frame = np.concatenate(self.detected_frame)
        det_u, det_v = np.concatenate(self.detected_u), np.concatenate(self.detected_v)
        order = np.argsort(det_frame, kind="stable")
        starts = np.searchsorted(det_frame[order], np.arange(n + 1))
        live = LivePoints()
        last_anchor = n
        rot = self.frame_rotations
        for c in range(n - 2, -1, -1):
            p = c + 1
            if p in self.cuts:     # never extend across a cut the forward pass found
                live = LivePoints()
                done += 1
                report(progress, done, total, f"tracking backward: frame {c + 1}/{n}, cut")
                continue
            seeds = order[starts[p]:starts[p + 1]]
            if seeds.size:
                fu, fv = det_u[seeds], det_v[seeds]
                lat = np.abs(self.views.latitude(fu, fv))
                polar = lat > self.pole_latitude
                for view, sel in ((EQUIRECT, ~polar), (ROTATED, polar)):
                    if sel.any():
                        u, v = self.views.convert(fu[sel], fv[sel], EQUIRECT, view)
                        live.add(seeds[sel], view, u, v, p, lat[sel])
            self.advance(live, p, c, rot[c] @ rot[p].T, estimate=False)
            if len(live):
                uf, vf = self._frame_positions
                # no duplicates: stop near another track's observation in this frame
                d = pixel_to_bearing(uf, vf, self.w, self.h)
                keep = np.ones(len(live), bool)
                other = self.forward_obs[c]
                if other is not None and other[0].size:
                    tree = cKDTree(pixel_to_bearing(other[1], other[2], self.w, self.h))
                    dist, _ = tree.query(d, k=1, distance_upper_bound=self.duplicate_chord)
                    keep &= ~np.isfinite(dist)
                if keep.sum() > 1:
                    ki = np.flatnonzero(keep)
                    pairs = cKDTree(d[ki]).query_pairs(self.duplicate_chord, output_type="ndarray")
                    if len(pairs):
                        a, b = ki[pairs[:, 0]], ki[pairs[:, 1]]
                        later = np.where(live.track_id[a] > live.track_id[b], a, b)
                        keep[later] = False  # the later one yields
                live.keep(keep)
                self._record(self.backward_obs, c, live.track_id, uf[keep], vf[keep])
            if last_anchor - c >= prm.anchor_every:
                live.reanchor(c, prm.max_template_age)
                last_anchor = c
            self._retain(live, (c,))
            done += 1
            report(progress, done, total, f"tracking backward: frame {c + 1}/{n}, "
                                          f"{len(live)} extended")

    def result(self) -> Tracks:
        parts = [(f, o) for f, o in enumerate(self.forward_obs) if o is not None]
        parts += [(f, o) for f, o in enumerate(self.backward_obs) if o is not None]
        if not parts or self.next_track_id == 0:
            return Tracks.empty(self.w, self.h, self.n_frames)
        frame = np.concatenate([np.full(o[0].size, f, np.int64) for f, o in parts])
        tid = np.concatenate([o[0] for _, o in parts])
        u = np.concatenate([o[1] for _, o in parts])
        v = np.concatenate([o[2] for _, o in parts])
        lengths = np.bincount(tid, minlength=self.next_track_id)
        keep_track = lengths >= self.params.min_track_length
        new_id = np.cumsum(keep_track) - 1
        sel = keep_track[tid]
        det_frame = np.concatenate(self.detected_frame)
        out = Tracks(frame[sel], new_id[tid[sel]], u[sel], v[sel], self.w, self.h, self.n_frames,
                     int(keep_track.sum()), det_frame[keep_track])
        out.breaks = {"cuts": sorted(self.cuts), "reacquired": self.reacquirer.revived}
        return out


def track_frames(frames, params: TrackingParams | None = None, mask=None,
                 progress: Progress | None = None) -> Tracks:
    """Track features through an equirectangular video held in memory.

    ``frames``: (N, H, W) grey or (N, H, W, 3) RGB uint8 (array, sequence of frames, or a frame
    source as :func:`_grey_frames` describes). The whole
    video is kept in memory as grey frames (750 × 1024×512 = 390 MB). ``mask``: optional (H, W)
    bool/uint8, True/non-zero = usable; no feature is detected outside it and a track that enters
    the unusable area ends. ``progress`` is updated once per frame and per pass (cancel raises
    ``Cancelled``). Returns :class:`Tracks` (empty for 0 frames, 1 frame or textureless video).
    """
    params = params or TrackingParams()
    grey, n, h, w = _grey_frames(frames)
    if n == 0:
        report(progress, 1, 1, "tracking: no frames")
        return Tracks.empty(w, h, 0)
    mask = _check_mask(mask, h, w)
    min_w = 2 * params.lk_win_size
    if w < min_w or h < min_w // 2 or h < params.lk_win_size:
        raise InputError(f"frames of {w}×{h} are too small to track (need at least "
                         f"{min_w}×{max(min_w // 2, params.lk_win_size)} with lk_win_size "
                         f"{params.lk_win_size})")
    tracker = _Tracker(grey, n, h, w, params, mask)
    backward = params.backward_pass and n > 1
    total = n + (n - 1 if backward else 0)
    report(progress, 0, total, "tracking")
    tracker.forward(progress, total)
    if backward:
        tracker.backward(progress, n, total)
    return tracker.result()
