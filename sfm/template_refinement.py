"""Refinement of the tracker's predictions against each feature's template (the paper's change 2).

Tracked frame to frame only, a feature slides over its object; refined against the patch where
it was anchored, it does not, so errors do not accumulate. The template is resampled through the
local affine map that the estimated camera rotation predicts between the anchor and the current
frame (rotating patches — at the poles, under pitch and roll — otherwise bias translation-only KLT
by ~0.1 px per degree), optionally composed with an estimated residual affine deformation
(``template_affine``: perspective change under camera translation), and its gain/bias is matched
on exposure changes. All points are refined by one OpenCV KLT call on two tile mosaics (templates
/ current image).
"""
from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .klt import Klt
from .live_points import LivePoints
from .params import TrackingParams
from .sphere_views import EQUIRECT, ROTATED, SphereViews, ViewImages, wrap_half


class TemplateRefiner:
    """Refines KLT predictions against the live points' templates (all points at once).

    ``frame_rotations`` is the tracker's array of frame orientations (frame-f bearing =
    ``frame_rotations[f]`` · frame-0 bearing), filled in as the tracker goes."""

    def __init__(self, params: TrackingParams, views: SphereViews, images: ViewImages,
                 frame_rotations: np.ndarray, klt: Klt):
        self.params = params
        self.views = views
        self.images = images
        self.frame_rotations = frame_rotations
        self.klt = klt
        self.window = (params.template_win_size, params.template_win_size)
        # template tiles: the KLT window plus room for the refinement to move
        self.tile_size = params.template_win_size + 2 * (int(math.ceil(params.template_max_shift_px)) + 1)

    def refine(self, live: LivePoints, gi: np.ndarray, x1: np.ndarray, c: int) -> None:
        """Refine the predictions ``x1[gi]`` (OpenCV coordinates of the padded views of frame c)
        in place against each feature's template; points whose template no longer matches keep
        their frame-to-frame prediction and are marked for re-anchoring.

        The template is the anchor patch resampled through the local affine map from the current
        frame to the anchor frame that the estimated camera rotation predicts (view to view, so
        rotating and distorting patches near the poles still match), composed with the point's
        residual deformation when ``template_affine``. The current image is cut into tiles around
        the predictions and one OpenCV KLT call (one level) on the two tile mosaics refines every
        position.
        """
        prm, m = self.params, self.views.margin
        f32 = np.float32
        n = gi.size
        cu = x1[gi, 0].astype(np.float64) + 0.5 - m
        cv_ = x1[gi, 1].astype(np.float64) + 0.5
        if prm.warp_templates:
            j00, j01, j10, j11 = self._template_map(live, gi, cu, cv_, c)
            det = j00 * j11 - j01 * j10
            sane = ((np.abs(det) > 0.25) & (np.abs(det) < 4.0) & (np.abs(j00) + np.abs(j01) < 3.0)
                    & (np.abs(j10) + np.abs(j11) < 3.0))
            if not sane.all():
                live.needs_anchor[gi[~sane]] = True
                keep = np.flatnonzero(sane)
                if keep.size == 0:
                    return
                gi = gi[keep]
                j00, j01, j10, j11 = j00[keep], j01[keep], j10[keep], j11[keep]
                n = gi.size
        else:
            j00 = j11 = np.ones(n)
            j01 = j10 = np.zeros(n)
        vc, va, af = live.view[gi], live.anchor_view[gi], live.anchor_frame[gi]
        # residual deformation A (current offsets = A · rotation-predicted offsets): the template
        # samples the anchor at  anchor + J · A⁻¹ · y
        d = live.deformation[gi]
        a00, a01, a10, a11 = 1.0 + d[:, 0], d[:, 1], d[:, 2], 1.0 + d[:, 3]
        adet = a00 * a11 - a01 * a10
        i00, i01, i10, i11 = a11 / adet, -a01 / adet, -a10 / adet, a00 / adet
        k00, k01 = j00 * i00 + j01 * i10, j00 * i01 + j01 * i11
        k10, k11 = j10 * i00 + j11 * i10, j10 * i01 + j11 * i11
        # --- template tiles (one remap per anchor image)
        s = self.tile_size
        half = s // 2
        o = np.arange(s, dtype=f32) - half
        ax = (live.anchor_u[gi] - 0.5 + m).astype(f32)
        ay = (live.anchor_v[gi] - 0.5).astype(f32)
        tmx = ((ax[:, None] + k01.astype(f32)[:, None] * o)[:, :, None]
               + (k00.astype(f32)[:, None] * o)[:, None, :]).reshape(n, s * s)
        tmy = ((ay[:, None] + k11.astype(f32)[:, None] * o)[:, :, None]
               + (k10.astype(f32)[:, None] * o)[:, None, :]).reshape(n, s * s)
        tiles_t = np.empty((n, s * s), np.uint8)
        key = af * 2 + va
        ukeys = np.unique(key)
        for k in ukeys:
            g = np.flatnonzero(key == k) if ukeys.size > 1 else slice(None)
            tiles_t[g] = cv2.remap(self.images.get(int(k // 2), int(k % 2)), tmx[g], tmy[g],
                                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        tiles_t = tiles_t.reshape(n, s, s)
        # --- current tiles: cut at whole pixels around the predictions (KLT gets the fraction)
        tiles_c = np.empty((n, s, s), np.uint8)
        ox0 = np.zeros(n, np.int64)
        oy0 = np.zeros(n, np.int64)
        for view in (EQUIRECT, ROTATED):
            g = np.flatnonzero(vc == view)
            if g.size:
                img = self.images.get(c, view)
                ox0[g] = np.clip(np.rint(x1[gi[g], 0]).astype(np.int64) - half, 0, img.shape[1] - s)
                oy0[g] = np.clip(np.rint(x1[gi[g], 1]).astype(np.int64) - half, 0, img.shape[0] - s)
                tiles_c[g] = sliding_window_view(img, (s, s))[oy0[g], ox0[g]]
        lk_t = self._match_exposure(tiles_t, tiles_c) if prm.template_gain else tiles_t
        # --- one KLT call (single level) on the two tile mosaics
        cols = min(n, 64)
        rows = -(-n // cols)

        def mosaic(t):
            full = np.zeros((rows * cols, s, s), np.uint8)
            full[:n] = t
            return np.ascontiguousarray(full.reshape(rows, cols, s, s).transpose(0, 2, 1, 3)
                                        .reshape(rows * s, cols * s))

        slot = np.arange(n)
        tile_x, tile_y = (slot % cols) * s, (slot // cols) * s
        centre = np.stack([tile_x + half, tile_y + half], axis=1).astype(f32)
        start = np.stack([tile_x + (x1[gi, 0] - ox0), tile_y + (x1[gi, 1] - oy0)], axis=1).astype(f32)
        res, st, err = self.klt(mosaic(lk_t), mosaic(tiles_c), centre, start, 0, self.window)
        pos = np.stack([res[:, 0] - tile_x + ox0, res[:, 1] - tile_y + oy0], axis=1).astype(f32)
        shift = pos - x1[gi]
        good = st & (err <= prm.template_max_error) & (np.hypot(shift[:, 0], shift[:, 1])
                                                         <= prm.template_max_shift_px)
        # --- residual deformation, re-estimated for a round-robin share of the points
        if prm.template_affine:
            sub = np.flatnonzero(good & ((live.track_id[gi] + c) % prm.affine_every == 0))
            if sub.size:
                da, p2, ok2 = self._affine_step(lk_t[sub], pos[sub], vc[sub], c)
                na00 = da[:, 0, 0] * a00[sub] + da[:, 0, 1] * a10[sub]
                na01 = da[:, 0, 0] * a01[sub] + da[:, 0, 1] * a11[sub]
                na10 = da[:, 1, 0] * a00[sub] + da[:, 1, 1] * a10[sub]
                na11 = da[:, 1, 0] * a01[sub] + da[:, 1, 1] * a11[sub]
                nd = np.stack([na00 - 1.0, na01, na10, na11 - 1.0], axis=1)
                sh2 = p2 - x1[gi[sub]]
                ok2 &= np.hypot(sh2[:, 0], sh2[:, 1]) <= prm.template_max_shift_px
                # a warp beyond the bound no longer describes the patch: a new template (kept
                # frozen instead, the stale warp biases every later match and the track slides)
                beyond = np.abs(nd).max(axis=1) > prm.template_max_deform
                live.needs_anchor[gi[sub[ok2 & beyond]]] = True
                ok2 &= ~beyond
                upd = sub[ok2]
                pos[upd] = p2[ok2]
                live.deformation[gi[upd]] = nd[ok2]
        x1[gi[good]] = pos[good]
        live.needs_anchor[gi[~good]] = True

    def _affine_step(self, tiles: np.ndarray, pos: np.ndarray, views: np.ndarray, c: int):
        """One inverse-compositional Gauss–Newton step of an affine warp (with gain and bias),
        vectorised: ``tiles`` (k, s, s) are the templates as used (already warped by the current
        estimate), ``pos`` the converged positions (padded coordinates of frame c). Returns ΔA
        (current = ΔA · template offsets), the corrected positions and a validity mask. The
        deformation changes slowly, so one step per frame keeps up with it."""
        prm = self.params
        f32 = np.float32
        k, s = tiles.shape[:2]
        r = prm.template_win_size // 2
        a, b = s // 2 - r, s // 2 + r + 1
        t = tiles.astype(f32)
        tpl = t[:, a:b, a:b].reshape(k, -1)
        tx = (0.5 * (t[:, a:b, a + 1:b + 1] - t[:, a:b, a - 1:b - 1])).reshape(k, -1)
        ty = (0.5 * (t[:, a + 1:b + 1, a:b] - t[:, a - 1:b - 1, a:b])).reshape(k, -1)
        o = np.arange(-r, r + 1, dtype=f32)
        gx = np.tile(o, o.size)            # column offset of every window pixel
        gy = np.repeat(o, o.size)          # row offset
        # current patch at the converged positions
        mx = pos[:, 0, None] + gx
        my = pos[:, 1, None] + gy
        iw = np.empty(mx.shape, f32)
        for view in (EQUIRECT, ROTATED):
            g = np.flatnonzero(views == view)
            if g.size:
                g = slice(None) if g.size == k else g
                iw[g] = cv2.remap(self.images.get(c, view), mx[g], my[g], cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REPLICATE)
        tz = tpl - tpl.mean(axis=1, keepdims=True)
        iz = iw - iw.mean(axis=1, keepdims=True)
        if prm.template_gain:
            gn = np.clip(np.einsum("np,np->n", iz, tz) / np.maximum(np.einsum("np,np->n", tz, tz), 1e-6),
                         0.25, 4.0)
            e = iz / gn[:, None] - tz
        else:
            e = iz - tz
        sd = (tx * gx, tx * gy, ty * gx, ty * gy, tx, ty)
        hess = np.empty((k, 6, 6))
        for i in range(6):
            for j in range(i, 6):
                hess[:, i, j] = hess[:, j, i] = np.einsum("np,np->n", sd[i], sd[j])
        rhs = np.stack([np.einsum("np,np->n", sd[i], e) for i in range(6)], axis=1)
        diag = np.einsum("nii->ni", hess)
        hess[:, np.arange(4), np.arange(4)] += (1e-3 * diag[:, :4].mean(axis=1) + 1e-6)[:, None]
        ok = np.linalg.det(hess[:, 4:, 4:]) > 1e-9 * np.maximum(diag[:, 4:].prod(axis=1), 1e-30)
        hess[~ok] = np.eye(6)
        dp = np.linalg.solve(hess, rhs[:, :, None])[:, :, 0].astype(f32)
        # W ← W ∘ W(Δp)⁻¹:  ΔA = (I + ΔD)⁻¹,  p ← p − ΔA Δt
        m00, m01, m10, m11 = 1 + dp[:, 0], dp[:, 1], dp[:, 2], 1 + dp[:, 3]
        dd = m00 * m11 - m01 * m10
        ok &= np.abs(dd) > 0.5
        dd = np.where(ok, dd, f32(1.0))
        da = np.stack([m11, -m01, -m10, m00], axis=1).reshape(-1, 2, 2) / dd[:, None, None]
        p2 = pos - np.matmul(da, dp[:, 4:, None])[:, :, 0]
        ok &= np.isfinite(p2).all(axis=1)
        return da, p2, ok

    def _template_map(self, live: LivePoints, gi, cu, cv_, c: int):
        """Local affine map (2×2 per point) from current-view pixels around ``(cu, cv_)`` in frame
        c to anchor-view pixels of each point's anchor frame, under the rotation-only model."""
        w = self.views.width
        n = gi.size
        vc, va, af = live.view[gi], live.anchor_view[gi], live.anchor_frame[gi]
        # view-c bearing → view-a bearing: Mₐᵀ G_a G_cᵀ M_c
        to_frame, rot = self.views.view_to_frame, self.frame_rotations
        q = np.transpose(to_frame[va], (0, 2, 1)) @ rot[af] @ rot[c].T[None] @ to_frame[vc]
        # central differences (±1 px)
        uu = np.concatenate([cu + 1.0, cu - 1.0, cu, cu])
        vv = np.concatenate([cv_, cv_, cv_ + 1.0, cv_ - 1.0])
        pu, pv = self.views.move(np.mod(uu, w), vv, np.concatenate([q, q, q, q]))
        pu, pv = pu.reshape(4, n), pv.reshape(4, n)
        return (0.5 * wrap_half(pu[0] - pu[1], w), 0.5 * wrap_half(pu[2] - pu[3], w),
                0.5 * (pv[0] - pv[1]), 0.5 * (pv[2] - pv[3]))

    def _match_exposure(self, tiles_t: np.ndarray, tiles_c: np.ndarray) -> np.ndarray:
        """Templates with the mean and contrast of their current tiles (over the KLT window)
        where these differ clearly (exposure, lighting); matching the statistics of two windows
        that are not exactly aligned adds noise of its own, hence the threshold."""
        n, s = tiles_t.shape[:2]
        r = self.params.template_win_size // 2
        a, b = s // 2 - r, s // 2 + r + 1
        tt = tiles_t[:, a:b, a:b].reshape(n, -1).astype(np.float32)
        ct = tiles_c[:, a:b, a:b].reshape(n, -1).astype(np.float32)
        mt, mc = tt.mean(axis=1), ct.mean(axis=1)
        st = np.sqrt(np.maximum(np.einsum("ij,ij->i", tt, tt) / tt.shape[1] - mt * mt, 0.0))
        sc = np.sqrt(np.maximum(np.einsum("ij,ij->i", ct, ct) / ct.shape[1] - mc * mc, 0.0))
        gain = np.clip(np.where(st > 1.0, sc / np.maximum(st, 1.0), 1.0), 0.25, 4.0)
        fix = np.abs(np.log(gain)) > math.log(1.0 + self.params.template_gain_min)
        fix |= np.abs(mc - mt) > 255.0 * self.params.template_gain_min
        if not fix.any():
            return tiles_t
        out = tiles_t.copy()
        t = tiles_t[fix].astype(np.float32)
        out[fix] = np.clip(np.rint((t - mt[fix, None, None]) * gain[fix][:, None, None]
                                   + mc[fix, None, None]), 0, 255).astype(np.uint8)
        return out
