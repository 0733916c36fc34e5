"""Re-acquiring the tracks lost at a break (blur, a hand over the lens, a dropped stretch).

At a cut the tracker ends every track (:mod:`sfm.tracking`). If the same place comes back into
view within ``reacquire_max_gap`` frames, the features that were live just before the break are
found again by KLT from the last good frame straight into the new one (a deeper pyramid, starting
from no motion, then again from the rotation those first matches give), checked forward–backward
and verified geometrically: one relative pose (essential matrix or pure rotation, RANSAC on the
bearings) must explain them. The survivors continue under their own track ids, so the pieces
before and after the break share tracks and points and the reconstruction is one trajectory.
A real cut to another scene finds too few consistent matches and stays a break.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .live_points import LivePoints
from .params import TrackingParams, TwoViewParams
from .sphere_views import EQUIRECT
from .two_view import estimate_relative_pose

MIN_TRACKED_FRAMES = 10
"""A new suspension replaces the pending one only if tracking ran this long since the last cut
(otherwise the frames between two cuts were themselves unusable: keep the older state)."""


class Reacquirer:
    def __init__(self, tracker, params: TrackingParams):
        self.t = tracker
        self.params = params
        self.points: LivePoints | None = None
        self.frame = -1
        self.last_cut = -10**9
        self.revived: list[dict] = []

    def needed_frames(self) -> tuple[int, ...]:
        return (self.frame,) if self.points is not None else ()

    def suspend(self, snapshot: LivePoints, p: int, c: int) -> None:
        """Tracking broke between frames p and c = p + 1: keep what was live in frame p."""
        tracked_since = c - self.last_cut
        self.last_cut = c
        if self.points is not None and tracked_since < MIN_TRACKED_FRAMES:
            return
        if len(snapshot) < self.params.reacquire_min_points:
            return
        self.points, self.frame = snapshot, p

    def try_revive(self, live: LivePoints, c: int) -> bool:
        """Look for the suspended points in frame c; add those found to ``live``."""
        prm, t = self.params, self.t
        if self.points is None:
            return False
        if c - self.frame > prm.reacquire_max_gap:
            self.points = None
            return False
        s = self.points
        uf, vf = t.views.to_frame(s.u, s.v, s.view)
        lat = np.abs(t.views.latitude(uf, vf))
        sel = lat <= t.pole_latitude
        if sel.sum() < prm.reacquire_min_points:
            return False
        ids, uf, vf, lat = s.track_id[sel], uf[sel], vf[sel], lat[sel]
        img_p, img_c = t.images.get(self.frame, EQUIRECT), t.images.get(c, EQUIRECT)
        x0 = t._cv(uf, vf)
        window = (prm.reacquire_win_size, prm.reacquire_win_size)
        levels = min(prm.lk_levels + 2, 6)
        ok, x1 = self._klt(img_p, img_c, x0, x0, levels, window, None)
        if ok.sum() < prm.reacquire_min_points:
            return False
        # the rotation these first matches give, then all points again from it
        dp = t.views.frame_bearings(uf[ok], vf[ok], np.zeros(int(ok.sum()), np.int8))
        dc = t.views.frame_bearings(x1[ok, 0] + 0.5 - t.margin, x1[ok, 1] + 0.5, np.zeros(int(ok.sum()), np.int8))
        r = Rotation.align_vectors(dc, dp)[0].as_matrix()
        gu, gv = t._predict(uf, vf, EQUIRECT, r)
        ok, x1 = self._klt(img_p, img_c, x0, t._cv(gu, gv), prm.lk_levels + 1, window, r.T)
        if ok.sum() < prm.reacquire_min_points:
            return False
        u1 = np.mod(x1[:, 0].astype(np.float64) + 0.5 - t.margin, t.w)
        v1 = x1[:, 1].astype(np.float64) + 0.5
        ok &= (v1 >= prm.border_px) & (v1 <= t.h - prm.border_px)
        idx = np.flatnonzero(ok)
        bp = t.views.frame_bearings(uf[idx], vf[idx], np.zeros(idx.size, np.int8))
        bc = t.views.frame_bearings(u1[idx], v1[idx], np.zeros(idx.size, np.int8))
        tv = TwoViewParams(min_inliers=prm.reacquire_min_points)
        res = estimate_relative_pose(bp, bc, tv, np.random.default_rng(c))
        n_inl = int(res.inliers.sum())
        if n_inl < prm.reacquire_min_points or n_inl < prm.reacquire_min_fraction * len(ids):
            return False
        keep = idx[res.inliers]
        have = set(live.track_id.tolist())
        keep = np.array([k for k in keep if int(ids[k]) not in have], np.int64)
        live.add(ids[keep], EQUIRECT, u1[keep], v1[keep], c, t.views.latitude(u1[keep], v1[keep]).__abs__())
        # the frame's orientation follows from the frame before the break (bearing_c = R·bearing_p)
        r_cp = Rotation.align_vectors(bc[res.inliers], bp[res.inliers])[0].as_matrix()
        t.frame_rotations[c] = r_cp @ t.frame_rotations[self.frame]
        self.revived.append({"frame": int(c), "from_frame": int(self.frame), "tracks": int(keep.size),
                             "of": int(len(s))})
        self.points = None
        return True

    def _klt(self, img_p, img_c, x0, start, levels, window, r_back):
        """Forward KLT with the forward–backward check; the way back starts from where the
        rotation ``r_back`` (None: no motion) moves the forward result, never from x0."""
        prm, t = self.params, self.t
        x1, st, err = t.klt(img_p, img_c, x0, start, levels, window)
        ok = st & (err <= prm.lk_max_error)
        if r_back is None:
            back_start = x1
        else:
            u1 = x1[:, 0].astype(np.float64) + 0.5 - t.margin
            v1 = x1[:, 1].astype(np.float64) + 0.5
            bu, bv = t._predict(np.where(np.isfinite(u1), u1, 0.0), np.where(np.isfinite(v1), v1, 0.0),
                                EQUIRECT, r_back)
            back_start = t._cv(bu, bv)
        back, st2, _ = t.klt(img_c, img_p, x1, back_start, levels, window)
        fb = np.hypot(back[:, 0] - x0[:, 0], back[:, 1] - x0[:, 1])
        ok &= st2 & (fb <= prm.fb_max_error_px) & np.all(np.isfinite(x1), axis=1)
        return ok, x1
