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

What keeps it cheap (about a sixth of the first version's time, as accurate): each reference
patch is sampled once, on its own tangent plane, when the track is anchored, and its part of the
Gauss–Newton system is prepared then (:class:`_Pool`); the in-plane rotation between the current
tangent plane carried to the reference and the reference's own is absorbed into the fitted affine
matrix (exact: two bases of one plane). A window's tangent-plane → pixel map is evaluated exactly
at 4 × 4 nodes and interpolated (:data:`NODES_PER_SIDE`); a point stops iterating once its step is
below ``full_res_tolerance_px``; the deformation is held to the one carried from the previous
frame by a prior in the normal equations (not by damping each step), so 3 iterations suffice.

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

import functools
import math
import time

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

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


NODES_PER_SIDE = 4
"""A window's tangent-plane → pixel map is evaluated exactly at 4 × 4 Chebyshev nodes over the
window and interpolated (bicubic Lagrange) to its pixels: off by ≤ 0.0003 px up to 60° latitude and
≤ 0.005 px at 75° (a 21-px window at 1920 px, ±1 px shift, 10 % deformation), far below
``cv2.remap``'s 1/32-px steps, at 16 exact evaluations per window instead of one per pixel."""


def _tangent_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of the tangent plane at bearings d (n, 3): e1 east (along increasing u),
    e2 = d × e1 (along increasing v); defined at the poles too."""
    lon = np.arctan2(d[:, 0], -d[:, 2])
    e1 = np.stack([np.cos(lon), np.zeros_like(lon), np.sin(lon)], axis=1)
    return e1, np.cross(d, e1)


def _atan_small(t: np.ndarray) -> np.ndarray:
    """arctan of small arguments: its series to t¹³ where |t| ≤ 0.3 everywhere (≤ 1e-9 off;
    numpy's arctan is several times slower), else numpy's."""
    if t.size and float(np.abs(t).max()) > 0.3:
        return np.arctan(t)
    t2 = t * t
    return t * (1.0 + t2 * (-1 / 3 + t2 * (1 / 5 + t2 * (-1 / 7 + t2 * (1 / 9 + t2 * (-1 / 11 + t2 / 13))))))


def _tangent_pixels(d, e1, e2, qx, qy, fw: int, fh: int, margin: int):
    """Padded OpenCV pixel coordinates (x, y) (float64) of the tangent-plane points ``q`` (n, K)
    around bearings d (gnomonic: ``d + δ(qx e1 + qy e2)``, δ one equatorial pixel), columns
    continuous across the seam around each point: the longitude and latitude relative to the
    centre's (tangents of the differences, so that only small arctangents are needed)."""
    delta = 2.0 * math.pi / fw
    bx, by, bz = (d[:, k, None] + delta * (qx * e1[:, k, None] + qy * e2[:, k, None]) for k in range(3))
    dx, dy, dz = d[:, 0, None], d[:, 1, None], d[:, 2, None]
    uc, vc = bearing_to_pixel(d, fw, fh)
    # longitude: the angle between the horizontal parts of b and d
    dlon = _atan_small((bz * dx - bx * dz) / (bx * dx + bz * dz))
    # latitude: tan(φ_b − φ_d) from tan φ_b and tan φ_d
    tb = by / np.sqrt(bx * bx + bz * bz)
    td = dy / np.sqrt(dx * dx + dz * dz)
    dlat = _atan_small((tb - td) / (1.0 + tb * td))
    u = uc[:, None] + dlon * (fw / (2.0 * math.pi))
    v = vc[:, None] - dlat * (fh / math.pi)
    return u - 0.5 + margin, v - 0.5


def _lagrange(nodes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(len(nodes), len(x)): the Lagrange basis polynomials of ``nodes`` at x."""
    out = np.ones((len(nodes), len(x)))
    for i, a in enumerate(nodes):
        for j, b in enumerate(nodes):
            if i != j:
                out[i] *= (x - b) / (a - b)
    return out


@functools.lru_cache(maxsize=8)
def _window(r: int, border: int):
    """A window of side 2(r + border) + 1 (row-major offsets gx, gy), the Chebyshev nodes (nx, ny)
    of :data:`NODES_PER_SIDE` ² over it and the interpolation matrix (nodes → window pixels, with
    a last row of ones that adds each point's centring constant: float32 (K + 1, P))."""
    h = r + border
    o = np.arange(-h, h + 1, dtype=np.float64)
    gx, gy = np.tile(o, o.size), np.repeat(o, o.size)
    m = NODES_PER_SIDE
    nd = h * np.cos(math.pi * (2 * np.arange(m) + 1) / (2 * m))
    lx, ly = _lagrange(nd, gx), _lagrange(nd, gy)
    mat = np.vstack([(lx[:, None, :] * ly[None, :, :]).reshape(m * m, -1), np.ones((1, gx.size))])
    return gx, gy, np.repeat(nd, m), np.tile(nd, m), np.ascontiguousarray(mat, dtype=np.float32)


def _window_pixels(d, e1, e2, p, b, geom, fw: int, fh: int, margin: int):
    """Padded pixel coordinates (x, y), float32 (n, P), of every window pixel o of each point
    sampled at tangent coordinates ``p + B · o`` (p (n, 2), B (n, 2, 2)) around bearings d: the
    exact map at the nodes, interpolated (around each point's mean, in float32)."""
    _, _, nx, ny, mat = geom
    qx = p[:, 0, None] + b[:, 0, 0, None] * nx + b[:, 0, 1, None] * ny
    qy = p[:, 1, None] + b[:, 1, 0, None] * nx + b[:, 1, 1, None] * ny
    vx, vy = _tangent_pixels(d, e1, e2, qx, qy, fw, fh, margin)
    v = np.concatenate([vx, vy])                  # (2n, K)
    c = v.mean(axis=1, keepdims=True)
    xy = np.hstack([v - c, c]).astype(np.float32) @ mat
    n = len(d)
    return xy[:n], xy[n:]


def _templates(img, d, e1, e2, win: int, fw: int, fh: int, margin: int) -> np.ndarray:
    """Each point's template: ``img`` (padded, float32) sampled on the tangent-plane grid of its
    bearing d spanned by (e1, e2) (window offsets and one pixel of border for the gradients),
    (n, win + 2, win + 2) float32."""
    n = len(d)
    geom = _window(win // 2, 1)
    eye = np.broadcast_to(np.eye(2), (n, 2, 2))
    x, y = _window_pixels(d, e1, e2, np.zeros((n, 2)), eye, geom, fw, fh, margin)
    tiles = cv2.remap(img, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    s = win + 2
    return tiles.reshape(n, s, s)


def _gauss_newton(sd: np.ndarray, t: np.ndarray, damping: float):
    """g (n, 8, P) (rows 0–5 the Gauss–Newton matrix, with the deformation's prior of weight
    λ = ``damping`` × its terms' mean curvature, applied to the steepest-descent images ``sd``,
    made zero-mean here; row 6 the zero-mean template, row 7 ones), g·template (n, 6), the
    template's energy, whether the fit is defined, and λ (H + λI)⁻¹'s deformation columns
    (n, 6, 4: the prior's part of a step)."""
    f32 = np.float32
    tz = t - t.mean(axis=1, keepdims=True)
    tt = np.einsum("np,np->n", tz, tz).astype(np.float64)
    sd = sd - sd.mean(axis=2, keepdims=True)    # the bias is fitted: zero-mean steepest descent
    hess = np.matmul(sd, np.swapaxes(sd, 1, 2)).astype(np.float64)
    diag = np.einsum("nii->ni", hess)
    hess[:, np.arange(4), np.arange(4)] += (damping * diag[:, :4].mean(axis=1) + 1e-6)[:, None]
    ok = (tt > 1e-6) & (np.linalg.det(hess[:, 4:, 4:]) > 1e-9 * np.maximum(diag[:, 4:].prod(axis=1), 1e-30))
    hess[~ok] = np.eye(6)
    g = np.empty((len(t), 8, t.shape[1]), f32)
    hinv = np.linalg.inv(hess)
    lam = damping * diag[:, :4].mean(axis=1) + 1e-6
    hd = hinv[:, :, :4] * lam[:, None, None]
    g[:, :6] = np.matmul(hinv.astype(f32), sd)
    g[:, 6] = tz
    g[:, 7] = 1.0
    gt = np.einsum("nkp,np->nk", g[:, :6], tz).astype(np.float64)
    return g, gt, tt, ok, hd


def _prepare(tiles: np.ndarray, damping: float) -> dict:
    """The inverse-compositional fit's per-template part, computed once per reference (``g``,
    ``gt``, ``tt``, ``ok`` of :func:`_gauss_newton`). The steepest-descent images are zero-mean
    (the bias is fitted), so a step needs no zero-mean patch: Δ = g·(patch / gain) − g·template."""
    f32 = np.float32
    n, s = tiles.shape[:2]
    r = s // 2 - 1
    t = tiles[:, 1:-1, 1:-1].reshape(n, -1)
    tx = (0.5 * (tiles[:, 1:-1, 2:] - tiles[:, 1:-1, :-2])).reshape(n, -1)
    ty = (0.5 * (tiles[:, 2:, 1:-1] - tiles[:, :-2, 1:-1])).reshape(n, -1)
    w = np.arange(-r, r + 1, dtype=f32)
    gx = np.tile(w, w.size)             # column offset of every window pixel
    gy = np.repeat(w, w.size)           # row offset
    sd = np.stack([tx * gx, tx * gy, ty * gx, ty * gy, tx, ty], axis=1)     # (n, 6, P)
    g, gt, tt, ok, hd = _gauss_newton(sd, t, damping)
    return {"g": g, "gt": gt, "tt": tt, "ok": ok, "hd": hd}


def _affine_lk(cur_img, prep: dict, rows, frame, b0, iterations: int, gain_min: float = 0.1,
               tol_px: float = 0.0, stats: dict | None = None):
    """Inverse-compositional affine Lucas–Kanade of many patches at once (with bias, and gain
    where the contrast differs clearly), on the sphere's tangent planes.

    ``prep`` from :func:`_prepare` of the templates (:func:`_templates`), point i's at row
    ``rows[i]`` (increasing; other rows are computed and dropped); ``frame`` = (d, e1, e2,
    fw, fh, margin): each point's predicted bearing and tangent plane in the current image
    ``cur_img`` (padded, float32). The current patch of point i is sampled at tangent
    coordinates ``p_i + B_i · o`` (o the template's offsets); p (start 0) and B (start ``b0``,
    (n, 2, 2)) are fitted. A point stops once an iteration moves its position by less than
    ``tol_px`` (0: every point runs every iteration); ``stats`` counts the points and the
    patches sampled. Returns p (n, 2, tangent pixels from the prediction), B and the normalised
    correlation of the last patch sampled (−1 where the fit is not defined). The deformation is
    a state carried from frame to frame: a prior (weight ``hd`` of :func:`_gauss_newton`) holds
    the frame's change of it small, B (I − D) ≈ B0, i.e. D ≈ I − B⁻¹B0 in the step's normal
    equations (H + λI) D = Jᵀe + λ (I − B⁻¹B0)."""
    d, e1, e2, fw, fh, margin = frame
    rows = np.asarray(rows)
    ok = prep["ok"][rows]
    n, npx = rows.size, prep["g"].shape[2]
    m_rows = len(prep["g"])
    r = int(round(math.sqrt(npx))) // 2
    geom = _window(r, 0)
    p = np.zeros((n, 2))
    b0 = np.asarray(b0, dtype=np.float64)
    b = b0.copy()
    cross = np.zeros(n)          # of the last patch sampled: Σ patch·template, Σ patch² (zero-mean)
    energy = np.ones(n)
    gain = None
    if stats is not None:
        stats["points"] += n
    g = prep["g"]
    gt, tt = prep["gt"][rows], prep["tt"][rows]
    act = np.flatnonzero(ok)      # the points still iterating
    buf = np.zeros((m_rows, npx), np.float32)
    for it in range(iterations):
        if act.size == 0:
            break
        x, y = _window_pixels(d[act], e1[act], e2[act], p[act], b[act], geom, fw, fh, margin)
        iw = cv2.remap(cur_img, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if stats is not None:
            stats["samples"] += len(act)
        ra = rows[act]
        if ra.size == m_rows:
            prod = np.matmul(g, iw[:, :, None])[:, :, 0]
        elif ra.size < 0.4 * m_rows:
            prod = np.matmul(g[ra], iw[:, :, None])[:, :, 0]
        else:   # the other rows are computed and dropped: cheaper than gathering g's
            buf[ra] = iw
            prod = np.matmul(g, buf[:, :, None])[ra, :, 0]
        prod = prod.astype(np.float64)
        cross[act] = prod[:, 6]
        energy[act] = np.einsum("np,np->n", iw, iw).astype(np.float64) - prod[:, 7] ** 2 / npx
        if gain is None:
            # contrast matched only where it differs clearly (exposure, lighting): fitting a
            # gain on every patch adds its own noise to the position (as the tracker's templates)
            gn = np.sqrt(np.maximum(energy, 0.0) / np.maximum(tt, 1e-6))
            gain = np.where(np.abs(np.log(np.maximum(gn, 1e-6))) > math.log(1.0 + gain_min),
                            np.clip(gn, 0.25, 4.0), 1.0)
        dp = prod[:, :6] / gain[act, None] - gt[act]
        if it:    # the prior on the frame's change of the deformation (zero at the start)
            ba, b0a = b[act], b0[act]
            det_b = ba[:, 0, 0] * ba[:, 1, 1] - ba[:, 0, 1] * ba[:, 1, 0]
            sane = np.abs(det_b) > 1e-6                  # a degenerate B: no prior term
            det_b = np.where(sane, det_b, 1.0)
            binv = np.stack([ba[:, 1, 1], -ba[:, 0, 1], -ba[:, 1, 0], ba[:, 0, 0]], axis=1).reshape(-1, 2, 2) / det_b[:, None, None]
            target = np.where(sane[:, None], (np.eye(2) - binv @ b0a).reshape(-1, 4), 0.0)
            dp += np.einsum("nij,nj->ni", prep["hd"][ra], target)
        # W ← W ∘ W(Δp)⁻¹:  B ← B (I + D)⁻¹,  p ← p − B_new Δt
        m00, m01, m10, m11 = 1.0 + dp[:, 0], dp[:, 1], dp[:, 2], 1.0 + dp[:, 3]
        det = m00 * m11 - m01 * m10
        step_ok = ok[act] & (np.abs(det) > 0.5) & np.isfinite(dp).all(axis=1)
        det = np.where(step_ok, det, 1.0)
        minv = np.stack([m11, -m01, -m10, m00], axis=1).reshape(-1, 2, 2) / det[:, None, None]
        b_new = b[act] @ minv
        p_new = p[act] - np.einsum("nij,nj->ni", b_new, dp[:, 4:])
        moved = np.hypot(p_new[:, 0] - p[act, 0], p_new[:, 1] - p[act, 1])
        upd = act[step_ok]
        b[upd], p[upd] = b_new[step_ok], p_new[step_ok]
        ok[act[~step_ok]] = False
        keep = step_ok & (moved > tol_px) if tol_px > 0.0 else step_ok
        if not keep.all():
            act = act[keep]
    # the correlation of the last patch sampled (one step before the final position: below the
    # tolerance where a point stopped early)
    ncc = cross / np.sqrt(np.maximum(energy * tt, 1e-12))
    return p, b, np.where(ok, ncc, -1.0)


class _Pool:
    """The prepared templates (:func:`_prepare`) of the tracks with a live reference, one row
    each in rows 0 … size − 1 (``slot[track]``, −1 for none): the fit reads them in place, in
    row order, instead of gathering them every frame; a re-anchored track's row is overwritten,
    rows of tracks that ended are filled by the last rows."""

    def __init__(self, n_tracks: int):
        self.slot = np.full(n_tracks, -1, np.int64)
        self.track = np.zeros(0, np.int64)
        self.arrays: dict[str, np.ndarray] = {}
        self.size = 0

    def view(self) -> dict:
        return {k: a[:self.size] for k, a in self.arrays.items()}

    def put(self, tracks: np.ndarray, prep: dict) -> None:
        new = tracks[self.slot[tracks] < 0]
        need = self.size + new.size
        if need > len(self.track):
            cap = max(need, 2 * len(self.track), 256)
            self.track = np.concatenate([self.track, np.zeros(cap - len(self.track), np.int64)])
            for k, a in prep.items():
                old = self.arrays.get(k)
                grown = np.zeros((cap,) + a.shape[1:], a.dtype)
                if old is not None:
                    grown[:self.size] = old[:self.size]
                self.arrays[k] = grown
        self.slot[new] = np.arange(self.size, need)
        self.track[self.size:need] = new
        self.size = need
        rows = self.slot[tracks]
        for k, a in prep.items():
            self.arrays[k][rows] = a

    def keep(self, alive_tracks: np.ndarray) -> None:
        """Drop the rows of the tracks not in ``alive_tracks`` (a mask over tracks)."""
        live = alive_tracks[self.track[:self.size]]
        if live.all():
            return
        dead = np.flatnonzero(~live)
        self.slot[self.track[dead]] = -1
        m = self.size - dead.size
        holes = dead[dead < m]
        movers = np.flatnonzero(live)
        movers = movers[movers >= m]
        for a in self.arrays.values():
            a[holes] = a[movers]
        self.track[holes] = self.track[movers]
        self.slot[self.track[holes]] = holes
        self.size = m


def refine_full_resolution(tracks: Tracks, full: list, params: TrackingParams) -> tuple[Tracks, dict]:
    """``tracks`` with observations in frames that have a full-size image (``full[f]``, (H, W)
    uint8 or None) refined there; positions stay in working pixels (float)."""
    # numpy's BLAS on one thread (as in the track stage): the many small products here run
    # several times slower where its threads spin against a loaded machine
    with threadpool_limits(limits=1, user_api="blas"):
        return _refine(tracks, full, params)


def _refine(tracks: Tracks, full: list, params: TrackingParams) -> tuple[Tracks, dict]:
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
    tol = float(params.full_res_tolerance_px)
    u, v = tracks.u, tracks.v
    bearings = tracks.bearings()
    starts = np.searchsorted(tracks.frame, np.arange(tracks.n_frames + 1))
    rot = _frame_rotations(tracks, bearings, starts)
    nt = tracks.n_tracks
    ref_frame = np.full(nt, -1, np.int64)
    ref_d = np.zeros((nt, 3))                  # bearing of each track's reference
    ref_basis = np.zeros((nt, 2, 3))           # and its tangent plane's (e1, e2)
    deform = np.zeros((nt, 4))                 # residual affine deformation (entries of A − I)
    offset = np.zeros((nt, 2))                 # last refined − tracker position (full-size px)
    obs_offset = np.zeros((len(tracks), 2))     # refined − tracker position (working px)
    obs_good = np.zeros(len(tracks), bool)
    # the live references' templates, prepared for the fit (_Pool: one row each, kept compact)
    pool = _Pool(nt)
    lat_ok_v = (tracks.height * (0.5 - pole / 180.0), tracks.height * (0.5 + pole / 180.0))
    max_step = params.full_res_max_shift_px * scale
    max_offset = params.full_res_max_offset_px * scale
    stats = {"points": 0, "samples": 0}
    for f in frames:
        cur = np.empty((fh, fw + 2 * margin), np.float32)      # wrapped at the seam
        cur[:, margin:-margin] = full[f]
        cur[:, :margin] = full[f][:, -margin:]
        cur[:, -margin:] = full[f][:, :margin]
        s = slice(starts[f], starts[f + 1])
        tr = tracks.track[s].astype(np.int64)
        x = np.stack([u[s] * scale - 0.5 + margin, v[s] * scale - 0.5], axis=1)
        pred = x + offset[tr]
        usable = (v[s] > lat_ok_v[0]) & (v[s] < lat_ok_v[1])
        has_ref = usable & (pool.slot[tr] >= 0)
        refined = pred.copy()
        good = np.zeros(len(tr), bool)
        too_far = np.zeros(len(tr), bool)
        # the predicted bearings and their tangent planes (east, down)
        d_pred = pixel_to_bearing(np.mod(pred[:, 0] + 0.5 - margin, fw), pred[:, 1] + 0.5, fw, fh)
        e1, e2 = _tangent_basis(d_pred)
        # each reference's prepared templates, and the in-plane rotation from the current
        # tangent plane (carried to the reference by the camera rotation) to the reference's own
        fit = np.flatnonzero(has_ref)
        if fit.size:
            fit = fit[np.argsort(pool.slot[tr[fit]])]       # in the pool's order
            rows = pool.slot[tr[fit]]
            # the current tangent planes carried to each reference frame by the camera rotation
            rf = ref_frame[tr[fit]]
            e1r = np.einsum("nij,nj->ni", rot[rf] @ rot[f].T, e1[fit])
            cs = np.einsum("nki,ni->nk", ref_basis[tr[fit]], e1r)
            cs /= np.maximum(np.hypot(cs[:, 0], cs[:, 1]), 1e-12)[:, None]
            # carried plane → reference plane: o_ref = R o, R = [[c, −s], [s, c]]; the patch at
            # the current offsets p + A·o is the template at R·o: the fit's matrix is B = A Rᵀ
            c_, s_ = cs[:, 0], cs[:, 1]
            rt = np.stack([c_, s_, -s_, c_], axis=1).reshape(-1, 2, 2)          # Rᵀ
            dm = deform[tr[fit]]
            a0 = np.stack([1.0 + dm[:, 0], dm[:, 1], dm[:, 2], 1.0 + dm[:, 3]], axis=1).reshape(-1, 2, 2)
            df, e1f, e2f = d_pred[fit], e1[fit], e2[fit]
            q, bfit, ncc = _affine_lk(cur, pool.view(), rows, (df, e1f, e2f, fw, fh, margin), a0 @ rt, iterations,
                                      params.template_gain_min, tol, stats)
            afit = bfit @ np.swapaxes(rt, 1, 2)
            dfm = np.stack([afit[:, 0, 0] - 1.0, afit[:, 0, 1], afit[:, 1, 0], afit[:, 1, 1] - 1.0], axis=1)
            px, py = _tangent_pixels(df, e1f, e2f, q[:, :1], q[:, 1:], fw, fh, margin)
            pos = np.stack([px[:, 0], py[:, 0]], axis=1)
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
        anchor = usable & (~has_ref | ~good | (age >= params.full_res_anchor_age)
                           | (np.abs(deform[tr]).max(axis=1) > params.full_res_max_deform))
        ref_frame[tr[anchor]] = f
        # an anchor is where its track's reference is defined: known by definition
        idx = starts[f] + np.flatnonzero(anchor)
        obs_offset[idx] = (refined[anchor] - x[anchor]) / scale
        obs_good[idx] = True
        ra = refined[anchor]
        ref_d[tr[anchor]] = pixel_to_bearing(np.mod(ra[:, 0] + 0.5 - margin, fw), ra[:, 1] + 0.5, fw, fh)
        deform[tr[anchor]] = 0.0
        report["anchors"] += int(anchor.sum())
        if anchor.any():
            ta = tr[anchor]
            o = np.argsort(ta)
            da = ref_d[ta[o]]
            b1, b2 = _tangent_basis(da)
            ref_basis[ta[o], 0], ref_basis[ta[o], 1] = b1, b2
            tiles = _templates(cur, da, b1, b2, win, fw, fh, margin)
            pool.put(ta[o], _prepare(tiles, params.full_res_deform_damping))
        # a reference is kept while its track goes on (a track back after a gap is anchored anew)
        seen = np.zeros(nt, bool)
        seen[tr] = True
        pool.keep(seen)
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
    report["samples_per_fit"] = round(stats["samples"] / max(stats["points"], 1), 2)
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
