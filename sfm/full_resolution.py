"""Refining tracked observations at the video's own resolution (tracking stays at working width).

The tracker works on frames area-averaged to the working width, where one pixel of 1920-px
footage is a third of a pixel. Here every kept full-size frame's observations are refined against
each track's reference patch at the video's resolution, with the local geometric model of the
tracker's templates (:mod:`sfm.template_refinement`): the reference patch is carried to the
current frame by the camera rotation between the two frames and by a residual affine deformation
(perspective change under camera translation), fitted with the position and carried from frame
to frame. Patches are sampled on each point's tangent plane of the sphere (gnomonic, one
equatorial pixel per step), not on the equirect grid, so the rotation's part of the warp is exact
and the affine deformation only has the scene's perspective to describe, at any latitude (on the
equirect grid a patch at 30–60° latitude is warped far from affinely by a change of latitude:
refining there made the room test's observations worse than the tracker's). Position and
deformation are fitted by an inverse-compositional affine Lucas–Kanade (bias always, gain where
the contrast differs clearly), all observations of a frame at once (numpy; one ``cv2.remap`` per
iteration).

A track's reference is where it was first seen; it is re-anchored when its deformation exceeds
``full_res_max_deform``, after ``full_res_anchor_age`` frames, or when a fit fails (correlation
below ``full_res_min_correlation``, a step of more than ``full_res_max_shift_px`` from the
prediction, or more than ``full_res_max_offset_px`` from the tracker's own position). The
prediction is the tracker's position plus the track's last refined offset. Observations not
refined (failed, beyond ``full_res_max_latitude_deg``) get the tracker's position plus their
track's offset interpolated between its refined observations, so that a track keeps one
definition of its point; frames without a full-size image are left as the tracker put them.
"""
from __future__ import annotations

import math
import time

import cv2
import numpy as np

from panocomp.engine.geometry import bearing_to_pixel, pixel_to_bearing

from .params import TrackingParams
from .tracks import Tracks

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


def _frame_rotations(tracks: Tracks, bearings: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Orientation of every frame relative to frame 0 (frame-f bearing = G[f] · frame-0 bearing),
    chained from robust fits between consecutive frames' common tracks. Only the templates' warp
    uses it, which the fitted deformation corrects: a slow drift of the chain does not matter."""
    g = np.repeat(np.eye(3)[None], tracks.n_frames, axis=0)
    for f in range(1, tracks.n_frames):
        a, b = slice(starts[f - 1], starts[f]), slice(starts[f], starts[f + 1])
        _, ia, ib = np.intersect1d(tracks.track[a], tracks.track[b], assume_unique=True, return_indices=True)
        r = _rotation(bearings[a][ia], bearings[b][ib]) if ia.size >= 8 else np.eye(3)
        g[f] = r @ g[f - 1]
    return g


QUADRATIC_LATITUDE_DEG = 40.0
"""Up to this |latitude| the templates and the fit sample through each window's quadratic
tangent-plane → pixel map (off by < 0.02 px at its corners in a 21-px window at 1920 px);
beyond it, through the exact map (the fit: in its last two iterations, where it converges)."""


def _tangent_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of the tangent plane at bearings d (n, 3): e1 east (along increasing u),
    e2 = d × e1 (along increasing v); defined at the poles too."""
    lon = np.arctan2(d[:, 0], -d[:, 2])
    e1 = np.stack([np.cos(lon), np.zeros_like(lon), np.sin(lon)], axis=1)
    return e1, np.cross(d, e1)


def _tangent_pixels(d, e1, e2, qx, qy, fw: int, fh: int, margin: int):
    """Padded OpenCV pixel coordinates (x, y) of the tangent-plane points ``q`` (n, P) around
    bearings d (gnomonic: ``d + δ(qx e1 + qy e2)``, δ one equatorial pixel), columns continuous
    across the seam around each point."""
    delta = 2.0 * math.pi / fw
    b = d[:, None, :] + delta * (qx[:, :, None] * e1[:, None, :] + qy[:, :, None] * e2[:, None, :])
    b /= np.linalg.norm(b, axis=2, keepdims=True)
    u, v = bearing_to_pixel(b.reshape(-1, 3), fw, fh)
    u, v = u.reshape(qx.shape), v.reshape(qx.shape)
    uc, _ = bearing_to_pixel(d, fw, fh)
    u = uc[:, None] + np.mod(u - uc[:, None] + fw / 2, fw) - fw / 2
    return (u - 0.5 + margin).astype(np.float32), (v - 0.5).astype(np.float32)


def _monomials(qx, qy):
    """(n, 6, P): 1, qx, qy, qx², qx·qy, qy² of tangent coordinates (n, P)."""
    return np.stack([np.ones_like(qx), qx, qy, qx * qx, qx * qy, qy * qy], axis=1)


def _quadratic_map(d, e1, e2, h: float, fw: int, fh: int, margin: int) -> np.ndarray:
    """Per point, the tangent-plane → padded-pixel map of :func:`_tangent_pixels` as a quadratic
    in (qx, qy) over the window (±h): coefficients (n, 2, 6) of 1, qx, qy, qx², qx·qy, qy² for x
    and y, from the exact map at the window's centre, edges and corners (central differences).
    The fit's iterations evaluate it instead of the exact map near the equator (a fraction of the
    cost; what the cubic terms leave grows with latitude: ≤ 0.01 px at 30°, 0.08 px at 60° at
    the corners of a 21-px window at 1920 px)."""
    n = len(d)
    k = np.array([[0, 0], [h, 0], [-h, 0], [0, h], [0, -h], [h, h], [h, -h], [-h, h], [-h, -h]], np.float64)
    qx = np.broadcast_to(k[None, :, 0], (n, 9))
    qy = np.broadcast_to(k[None, :, 1], (n, 9))
    mx, my = _tangent_pixels(d, e1, e2, qx, qy, fw, fh, margin)
    out = np.empty((n, 2, 6))
    for c, m in enumerate((mx.astype(np.float64), my.astype(np.float64))):
        f0, fxp, fxm, fyp, fym, fpp, fpm, fmp, fmm = m.T
        out[:, c, 0] = f0
        out[:, c, 1] = (fxp - fxm) / (2 * h)
        out[:, c, 2] = (fyp - fym) / (2 * h)
        out[:, c, 3] = (fxp - 2 * f0 + fxm) / (2 * h * h)
        out[:, c, 4] = (fpp - fpm - fmp + fmm) / (4 * h * h)
        out[:, c, 5] = (fyp - 2 * f0 + fym) / (2 * h * h)
    return out


def _template_tiles(ref_img, d_ref, e1, e2, win: int, fw: int, fh: int, margin: int) -> np.ndarray:
    """Each point's template: ``ref_img`` sampled on the tangent-plane grid (window offsets and
    one pixel of border for the gradients) spanned by (e1, e2) at its reference bearing,
    (n, win + 2, win + 2) float32."""
    n = len(d_ref)
    r = win // 2
    o = np.arange(-r - 1, r + 2, dtype=np.float64)
    s = o.size
    qx = np.broadcast_to(np.tile(o, s)[None], (n, s * s))
    qy = np.broadcast_to(np.repeat(o, s)[None], (n, s * s))
    cm = _quadratic_map(d_ref, e1, e2, float(r + 1), fw, fh, margin)
    mx = np.einsum("nk,nkp->np", cm[:, 0], _monomials(qx, qy)).astype(np.float32)
    my = np.einsum("nk,nkp->np", cm[:, 1], _monomials(qx, qy)).astype(np.float32)
    far = np.flatnonzero(np.abs(d_ref[:, 1]) > math.sin(math.radians(QUADRATIC_LATITUDE_DEG)))
    if far.size:
        mx[far], my[far] = _tangent_pixels(d_ref[far], e1[far], e2[far], qx[far], qy[far], fw, fh, margin)
    tiles = cv2.remap(ref_img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return tiles.reshape(n, s, s).astype(np.float32)


def _affine_lk(cur_img, tiles, frame, deform, iterations: int, damping: float = 1e-3, gain_min: float = 0.1):
    """Inverse-compositional affine Lucas–Kanade of many patches at once (with bias, and gain
    where the contrast differs clearly), on the sphere's tangent planes.

    ``tiles`` from :func:`_template_tiles`; ``frame`` = (quadratic, (indices, exact)): each
    point's tangent-plane → pixel map in the current image ``cur_img`` (padded, float32) around
    its predicted bearing, as the quadratic of :func:`_quadratic_map`, and for the points at
    ``indices`` the exact map ``exact(indices, qx, qy) → (x, y)``.
    The current patch of point i is sampled at tangent coordinates ``p_i + A_i · o``; p (start
    0) and the deformation A (``deform``: entries of A − I, (n, 4)) are fitted. Returns p (n, 2,
    tangent pixels from the prediction), the deformations and the normalised correlation of the
    final patches (−1 where the fit is not defined). ``damping`` (a share of the deformation
    terms' mean curvature added to them) makes each frame's change of the deformation a damped
    step: the deformation is a state carried from frame to frame."""
    f32 = np.float32
    n, s = tiles.shape[:2]
    r = s // 2 - 1
    t = tiles[:, 1:-1, 1:-1].reshape(n, -1)
    tx = (0.5 * (tiles[:, 1:-1, 2:] - tiles[:, 1:-1, :-2])).reshape(n, -1)
    ty = (0.5 * (tiles[:, 2:, 1:-1] - tiles[:, :-2, 1:-1])).reshape(n, -1)
    w = np.arange(-r, r + 1, dtype=f32)
    gx = np.tile(w, w.size)             # column offset of every window pixel
    gy = np.repeat(w, w.size)           # row offset
    tz = t - t.mean(axis=1, keepdims=True)
    tt = np.einsum("np,np->n", tz, tz).astype(np.float64)
    sd = np.stack([tx * gx, tx * gy, ty * gx, ty * gy, tx, ty], axis=1)     # (n, 6, P)
    sd -= sd.mean(axis=2, keepdims=True)        # the bias is fitted: zero-mean steepest descent
    hess = np.matmul(sd, np.swapaxes(sd, 1, 2)).astype(np.float64)
    diag = np.einsum("nii->ni", hess)
    hess[:, np.arange(4), np.arange(4)] += (damping * diag[:, :4].mean(axis=1) + 1e-6)[:, None]
    ok = (tt > 1e-6) & (np.linalg.det(hess[:, 4:, 4:]) > 1e-9 * np.maximum(diag[:, 4:].prod(axis=1), 1e-30))
    hess[~ok] = np.eye(6)
    g = np.matmul(np.linalg.inv(hess).astype(f32), sd)                       # (n, 6, P)
    cm, exact = frame
    basis = np.stack([np.ones_like(gx), gx, gy, gx * gx, gx * gy, gy * gy])       # (6, P)
    p = np.zeros((n, 2))
    a = np.empty((n, 2, 2))
    a[:, 0, 0], a[:, 0, 1], a[:, 1, 0], a[:, 1, 1] = (1.0 + deform[:, 0], deform[:, 1], deform[:, 2],
                                                      1.0 + deform[:, 3])

    def sample(final: bool):
        # the quadratic map of q = p + A·o, as a quadratic in the window offsets o: per point six
        # coefficients, then one small matrix product gives every sample position
        al = np.stack([p[:, 0], a[:, 0, 0], a[:, 0, 1]], axis=1)     # qx as a linear form in (1, ox, oy)
        be = np.stack([p[:, 1], a[:, 1, 0], a[:, 1, 1]], axis=1)

        def prod(l, m):
            return np.stack([l[:, 0] * m[:, 0], l[:, 0] * m[:, 1] + l[:, 1] * m[:, 0],
                             l[:, 0] * m[:, 2] + l[:, 2] * m[:, 0], l[:, 1] * m[:, 1],
                             l[:, 1] * m[:, 2] + l[:, 2] * m[:, 1], l[:, 2] * m[:, 2]], axis=1)

        lin_a = np.concatenate([al, np.zeros((n, 3))], axis=1)
        lin_b = np.concatenate([be, np.zeros((n, 3))], axis=1)
        terms = np.stack([np.eye(6)[0][None].repeat(n, 0), lin_a, lin_b, prod(al, al), prod(al, be),
                          prod(be, be)], axis=1)                     # (n, 6 terms, 6 o-coefficients)
        coef = np.matmul(cm, terms)                                  # (n, 2, 6)
        xy = np.matmul(coef.astype(f32), basis)                      # (n, 2, P)
        if final and exact[0].size:   # far from the equator the quadratic is not close enough:
            # the last iterations (where the fit converges) sample through the exact map
            i = exact[0]
            qx = p[i, 0, None] + a[i, 0, 0, None] * gx + a[i, 0, 1, None] * gy
            qy = p[i, 1, None] + a[i, 1, 0, None] * gx + a[i, 1, 1, None] * gy
            xy[i, 0], xy[i, 1] = exact[1](i, qx, qy)
        iw = cv2.remap(cur_img, xy[:, 0], xy[:, 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return iw - iw.mean(axis=1, keepdims=True)

    # contrast matched only where it differs clearly (exposure, lighting): fitting a gain on
    # every patch adds its own noise to the position (as the tracker's templates, gain_min)
    iz = sample(False)
    gain = np.sqrt(np.einsum("np,np->n", iz, iz) / np.maximum(tt, 1e-6))
    gain = np.where(np.abs(np.log(np.maximum(gain, 1e-6))) > math.log(1.0 + gain_min),
                    np.clip(gain, 0.25, 4.0), 1.0).astype(f32)
    for it in range(iterations):
        if it:
            iz = sample(it >= iterations - 2)
        e = iz / gain[:, None] - tz
        dp = np.matmul(g, e[:, :, None])[:, :, 0].astype(np.float64)
        # W ← W ∘ W(Δp)⁻¹:  A ← A (I + D)⁻¹,  p ← p − A_new Δt
        m00, m01, m10, m11 = 1.0 + dp[:, 0], dp[:, 1], dp[:, 2], 1.0 + dp[:, 3]
        det = m00 * m11 - m01 * m10
        step_ok = ok & (np.abs(det) > 0.5) & np.isfinite(dp).all(axis=1)
        det = np.where(step_ok, det, 1.0)
        minv = np.stack([m11, -m01, -m10, m00], axis=1).reshape(n, 2, 2) / det[:, None, None]
        a_new = a @ minv
        p_new = p - np.einsum("nij,nj->ni", a_new, dp[:, 4:])
        a[step_ok], p[step_ok] = a_new[step_ok], p_new[step_ok]
        ok &= step_ok
    iz = sample(True)
    ncc = np.einsum("np,np->n", iz, tz) / np.sqrt(np.maximum(np.einsum("np,np->n", iz, iz) * tt, 1e-12))
    d = np.stack([a[:, 0, 0] - 1.0, a[:, 0, 1], a[:, 1, 0], a[:, 1, 1] - 1.0], axis=1)
    return p, d, np.where(ok, ncc, -1.0)


def refine_full_resolution(tracks: Tracks, full: list, params: TrackingParams) -> tuple[Tracks, dict]:
    """``tracks`` with observations in frames that have a full-size image (``full[f]``, (H, W)
    uint8 or None) refined there; positions stay in working pixels (float)."""
    t0 = time.perf_counter()
    report = {"frames": 0, "refined": 0, "kept": 0, "near_poles": 0, "refused_correlation": 0,
              "refused_step": 0, "anchors": 0, "time_s": 0.0}
    frames = [f for f in range(min(len(full), tracks.n_frames)) if full[f] is not None]
    if not frames or len(tracks) == 0:
        return tracks, report
    fh, fw = full[frames[0]].shape[:2]
    scale = fw / tracks.width
    win = int(params.full_res_win_size)
    pole = params.full_res_max_latitude_deg
    # a window's columns spread as 1/cos(latitude): the seam padding covers the widest one
    margin = int(math.ceil((win // 2 + 2) / max(math.cos(math.radians(pole)), 0.05))) + 4
    iterations = int(params.full_res_iterations)
    u, v = tracks.u, tracks.v
    bearings = tracks.bearings()
    starts = np.searchsorted(tracks.frame, np.arange(tracks.n_frames + 1))
    rot = _frame_rotations(tracks, bearings, starts)
    nt = tracks.n_tracks
    ref_frame = np.full(nt, -1, np.int64)
    ref_d = np.zeros((nt, 3))                  # bearing of each track's reference
    deform = np.zeros((nt, 4))                 # residual affine deformation (entries of A − I)
    offset = np.zeros((nt, 2))                 # last refined − tracker position (full-size px)
    obs_offset = np.zeros((len(tracks), 2))     # refined − tracker position (working px)
    obs_good = np.zeros(len(tracks), bool)
    padded: dict[int, np.ndarray] = {}
    lat_ok_v = (tracks.height * (0.5 - pole / 180.0), tracks.height * (0.5 + pole / 180.0))
    max_step = params.full_res_max_shift_px * scale
    max_offset = params.full_res_max_offset_px * scale
    for f in frames:
        padded[f] = cv2.copyMakeBorder(full[f], 0, 0, margin, margin, cv2.BORDER_WRAP)
        s = slice(starts[f], starts[f + 1])
        tr = tracks.track[s].astype(np.int64)
        x = np.stack([u[s] * scale - 0.5 + margin, v[s] * scale - 0.5], axis=1)
        pred = x + offset[tr]
        usable = (v[s] > lat_ok_v[0]) & (v[s] < lat_ok_v[1])
        has_ref = usable & (ref_frame[tr] >= 0)
        refined = pred.copy()
        good = np.zeros(len(tr), bool)
        too_far = np.zeros(len(tr), bool)
        # the predicted bearings and their tangent planes (east, down)
        d_pred = pixel_to_bearing(np.mod(pred[:, 0] + 0.5 - margin, fw), pred[:, 1] + 0.5, fw, fh)
        e1, e2 = _tangent_basis(d_pred)
        # templates from each reference image, then one fit of every point of the frame
        fit = np.zeros(0, np.int64)
        tiles = []
        for r in np.unique(ref_frame[tr[has_ref]]).tolist():
            g = np.flatnonzero(has_ref & (ref_frame[tr] == r))
            if len(g) < 3:
                continue
            if r not in padded:      # a track back after a gap (re-acquired)
                padded[r] = cv2.copyMakeBorder(full[r], 0, 0, margin, margin, cv2.BORDER_WRAP)
            # the current tangent plane carried to the reference by the camera rotation
            r_rc = rot[r] @ rot[f].T
            dr = ref_d[tr[g]]
            e1r = e1[g] @ r_rc.T
            e1r -= np.einsum("ni,ni->n", e1r, dr)[:, None] * dr
            e1r /= np.linalg.norm(e1r, axis=1, keepdims=True)
            tiles.append(_template_tiles(padded[r], dr, e1r, np.cross(dr, e1r), win, fw, fh, margin))
            fit = np.concatenate([fit, g])
        if fit.size:
            df, e1f, e2f = d_pred[fit], e1[fit], e2[fit]
            qmap = _quadratic_map(df, e1f, e2f, float(win // 2), fw, fh, margin)
            far = np.flatnonzero(np.abs(df[:, 1]) > math.sin(math.radians(QUADRATIC_LATITUDE_DEG)))
            exact = (far, lambda i, qx, qy: _tangent_pixels(df[i], e1f[i], e2f[i], qx, qy, fw, fh, margin))
            q, dfm, ncc = _affine_lk(padded[f].astype(np.float32), np.concatenate(tiles), (qmap, exact),
                                     deform[tr[fit]], iterations, params.full_res_deform_damping,
                                     params.template_gain_min)
            qx, qy = q[:, :1], q[:, 1:]
            pos = np.stack(_tangent_pixels(d_pred[fit], e1[fit], e2[fit], qx, qy, fw, fh, margin), axis=1)[:, :, 0]
            pos = pos.astype(np.float64)
            pos[:, 0] = pred[fit, 0] + np.mod(pos[:, 0] - pred[fit, 0] + fw / 2, fw) - fw / 2
            step = np.hypot(pos[:, 0] - pred[fit, 0], pos[:, 1] - pred[fit, 1])
            off = np.hypot(pos[:, 0] - x[fit, 0], pos[:, 1] - x[fit, 1])
            corr_ok = ncc >= params.full_res_min_correlation
            step_ok = (step <= max_step) & (off <= max_offset) & np.isfinite(pos).all(axis=1)
            ok = corr_ok & step_ok
            too_far[fit] = off > max_offset
            report["refused_correlation"] += int((~corr_ok).sum())
            report["refused_step"] += int((corr_ok & ~step_ok).sum())
            refined[fit[ok]] = pos[ok]
            good[fit[ok]] = True
            deform[tr[fit[ok]]] = dfm[ok]
        offset[tr[good]] = refined[good] - x[good]
        # a failed fit is re-anchored where the prediction puts it (the track keeps its
        # definition), or where the tracker puts it if the fit walked away from the tracker
        # (both definitions agree again from there on)
        reset = has_ref & ~good & too_far
        offset[tr[reset]] = 0.0
        refined[reset] = x[reset]
        obs_offset[starts[f] + np.flatnonzero(good)] = offset[tr[good]] / scale
        obs_good[starts[f] + np.flatnonzero(good)] = True
        report["refined"] += int(good.sum())
        report["kept"] += int(len(tr) - good.sum())
        report["near_poles"] += int((~usable).sum())
        # (re-)anchor: new tracks, failed fits, deformations beyond the bound, old references
        age = f - ref_frame[tr]
        anchor = usable & ((ref_frame[tr] < 0) | (has_ref & ~good) | (age >= params.full_res_anchor_age)
                           | (np.abs(deform[tr]).max(axis=1) > params.full_res_max_deform))
        ref_frame[tr[anchor]] = f
        # an anchor is where its track's reference is defined: known by definition
        idx = starts[f] + np.flatnonzero(anchor)
        obs_offset[idx] = (refined[anchor] - x[anchor]) / scale
        obs_good[idx] = True
        ref_d[tr[anchor]] = pixel_to_bearing(np.mod(refined[anchor, 0] + 0.5 - margin, fw),
                                             refined[anchor, 1] + 0.5, fw, fh)
        deform[tr[anchor]] = 0.0
        report["anchors"] += int(anchor.sum())
        live_refs = set(np.unique(ref_frame[tr[ref_frame[tr] >= 0]]).tolist())
        for k in [k for k in padded if k not in live_refs and k != f]:
            del padded[k]
    # every other observation of a refined track in these frames: the tracker's position plus the
    # track's offset, interpolated between its refined observations before and after
    # (frames without a full-size image are left as the tracker put them)
    off = _interpolated_offsets(tracks, obs_offset, obs_good)
    has_full = np.zeros(tracks.n_frames, bool)
    has_full[frames] = True
    off[~has_full[tracks.frame]] = 0.0
    u = np.mod(tracks.u + off[:, 0], tracks.width)
    u = np.where(u >= tracks.width, 0.0, u)
    v = np.clip(tracks.v + off[:, 1], 0.0, tracks.height)
    report["frames"] = len(frames)
    report["time_s"] = round(time.perf_counter() - t0, 4)
    out = Tracks(tracks.frame, tracks.track, u, v, tracks.width, tracks.height, tracks.n_frames, tracks.n_tracks,
                 tracks.detected_frame, tracks.breaks)
    return out, report


def _interpolated_offsets(tracks: Tracks, offset: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Per observation: ``offset`` where ``known``, elsewhere interpolated linearly in the frame
    index between the same track's nearest known observations before and after (the nearest one
    beyond either end; zero for a track with none)."""
    order = np.lexsort((tracks.frame, tracks.track))
    tr, fr, kn = tracks.track[order], tracks.frame[order].astype(np.float64), known[order]
    idx = np.arange(len(order))
    prev = np.maximum.accumulate(np.where(kn, idx, -1))
    nxt = np.minimum.accumulate(np.where(kn, idx, len(order))[::-1])[::-1]
    has_p = (prev >= 0) & (tr[np.maximum(prev, 0)] == tr)
    has_n = (nxt < len(order)) & (tr[np.minimum(nxt, len(order) - 1)] == tr)
    pc, nc = np.maximum(prev, 0), np.minimum(nxt, len(order) - 1)
    span = np.where(has_p & has_n, fr[nc] - fr[pc], 1.0)
    t = np.where(has_p & has_n, (fr - fr[pc]) / np.maximum(span, 1.0), np.where(has_n, 1.0, 0.0))[:, None]
    o = offset[order]
    sorted_off = np.where((has_p | has_n)[:, None], (1.0 - t) * o[pc] + t * o[nc], 0.0)
    out = np.empty_like(offset)
    out[order] = sorted_off
    return out


def full_every(n_frames: int, width: int, height: int, budget_mb: float) -> int:
    """Keep every k-th full-size frame so that the kept grey frames fit ``budget_mb``."""
    per = width * height / 1e6
    return max(1, math.ceil(n_frames * per / max(budget_mb, 1e-6)))
