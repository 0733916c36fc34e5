"""Spherical bundle adjustment on the tangential error (paper Sec. 3.4, eq. 1 and 4).

Residual of an observation with unit bearing ``b`` of a point ``P`` in camera coordinates: the
stereographic tangent-plane vector ``2·Eᵀp̂ / (1 + bᵀp̂)`` (E: a tangent basis at b, p̂ = P/‖P‖),
whose length is exactly the paper's ε_t = 2·tan(θ/2). Cameras are camera-to-world rotations updated
on the right, ``R = R₀·exp([δ]×)``, and centres; the Jacobian is analytic and sparse. The gauge is
fixed explicitly: the first camera's pose is held, and the distance between two chosen cameras
(the first baseline) is held by a stiff prior, which fixes the scale.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from panocomp.engine.geometry import rotation_from_rotvec

from .params import BundleParams


@dataclass
class BundleResult:
    rotations: np.ndarray
    centres: np.ndarray
    points: np.ndarray
    errors_rad: np.ndarray
    """Final angular error per observation."""
    initial_cost: float
    final_cost: float
    iterations: int
    message: str
    inliers: np.ndarray | None = None
    """Observations kept by :func:`robust_bundle_adjust` (all, for a plain solve)."""


def tangent_bases(b: np.ndarray) -> np.ndarray:
    """(M,3,2) orthonormal bases of the tangent planes at unit bearings ``b`` (any direction, poles too)."""
    helper = np.where(np.abs(b[:, 1:2]) < 0.9, np.array([[0.0, 1.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    e1 = np.cross(helper, b)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(b, e1)
    return np.stack([e1, e2], axis=2)


def observation_residuals(rotations, centres, points, cam, pt, bearings, bases):
    """(M,2) stereographic residuals and the camera-frame points (M,3)."""
    p_cam = np.einsum("mji,mj->mi", rotations[cam], points[pt] - centres[cam])
    n = np.linalg.norm(p_cam, axis=1, keepdims=True)
    ph = p_cam / np.maximum(n, 1e-300)
    den = 1.0 + np.sum(bearings * ph, axis=1, keepdims=True)
    r = 2.0 * np.einsum("mik,mi->mk", bases, ph) / np.maximum(den, 1e-12)
    return r, p_cam


def observation_errors(rotations, centres, points, cam, pt, bearings) -> np.ndarray:
    p_cam = np.einsum("mji,mj->mi", rotations[cam], points[pt] - centres[cam])
    cross = np.linalg.norm(np.cross(p_cam, bearings), axis=1)
    return np.arctan2(cross, np.sum(p_cam * bearings, axis=1))


GROSS_ERROR_RESIDUAL = 2.0 * np.tan(np.deg2rad(30.0) / 2)
"""Beyond 30° an observation is a gross outlier: weight 0 and constant cost (truncated Huber).

The stereographic residual grows without bound toward the antipode, so an untruncated Huber
would let a few mismatched bearings dominate the normal equations."""


POINT_DAMPING = 1e-6
"""Relative damping of the 3×3 point blocks (keeps points seen from one direction solvable)."""


def _huber_weights(norms: np.ndarray, k: float) -> np.ndarray:
    w = np.where(norms <= k, 1.0, k / np.maximum(norms, 1e-300))
    return np.where(norms > GROSS_ERROR_RESIDUAL, 0.0, w)


def _huber_cost(norms: np.ndarray, k: float) -> float:
    n = np.minimum(norms, GROSS_ERROR_RESIDUAL)
    return float(np.sum(np.where(n <= k, 0.5 * n**2, k * n - 0.5 * k * k)))


class _SegmentSum:
    """Sums rows of (M, …) arrays into ``n`` bins by a fixed index: one sparse (n × M) product.

    Built once per solve and reused every iteration (3–4× faster than a bincount per column;
    CSC, one column per observation, takes contiguous rows fastest)."""

    def __init__(self, index: np.ndarray, n: int):
        m = len(index)
        self.n = n
        self.matrix = sp.csc_matrix((np.ones(m), (np.asarray(index, np.int64), np.arange(m))), shape=(n, m))

    def __call__(self, values: np.ndarray) -> np.ndarray:
        flat = values.reshape(len(values), int(np.prod(values.shape[1:], dtype=np.int64)))  # M may be 0
        return np.asarray(self.matrix @ flat).reshape((self.n,) + values.shape[1:])


def bundle_adjust(rotations: np.ndarray, centres: np.ndarray, points: np.ndarray, cam: np.ndarray,
                  pt: np.ndarray, bearings: np.ndarray, params: BundleParams | None = None,
                  fixed_cameras: np.ndarray | None = None, scale_pair: tuple[int, int] | None = None,
                  optimise_points: bool = True) -> BundleResult:
    """Jointly refine camera-to-world poses and points; returns new arrays (inputs untouched).

    Levenberg–Marquardt on the Huber cost (per-observation IRLS weights) with the points eliminated
    by the Schur complement, so each step solves only a 6C×6C camera system.
    ``cam``/``pt``: camera and point index of each observation; ``bearings`` its unit bearing.
    ``fixed_cameras`` (default: camera 0) keep their pose; ``scale_pair`` (i, j) keeps ‖cᵢ − cⱼ‖.
    """
    params = params or BundleParams()
    rot = np.asarray(rotations, np.float64).copy()
    cen = np.asarray(centres, np.float64).copy()
    pts = np.asarray(points, np.float64).copy()
    cam = np.asarray(cam, np.int64)
    pt = np.asarray(pt, np.int64)
    b = np.asarray(bearings, np.float64)
    n_cam, n_pt = len(rot), len(pts)
    fixed = np.zeros(n_cam, bool)
    fixed[[0] if fixed_cameras is None else fixed_cameras] = True
    free = np.flatnonzero(~fixed)
    slot = np.full(n_cam, -1)
    slot[free] = np.arange(len(free))
    n_free = len(free)
    k_huber = 2.0 * np.tan(0.5 * np.deg2rad(params.huber_deg))
    scale_w = 1e3
    d0 = float(np.linalg.norm(cen[scale_pair[0]] - cen[scale_pair[1]])) if scale_pair else 0.0
    cam_all, pt_all, b_all = cam, pt, b
    # observations whose camera moves first (in the Schur layout's order), then the others:
    # the per-camera sums and the layout's blocks are then slices, not gathers
    moving = np.flatnonzero(slot[cam] >= 0)
    still = np.flatnonzero(slot[cam] < 0)
    schur = _SchurLayout(slot[cam[moving]], pt[moving], n_free, n_pt) if optimise_points else None
    if optimise_points:
        perm = np.concatenate([moving[schur.order], still])
        cam, pt, b = cam[perm], pt[perm], b[perm]
        bases = tangent_bases(b)
        still_cost = 0.0
    else:
        # fixed cameras looking at fixed points: a constant part of the cost, counted once
        still_cost = _huber_cost(np.linalg.norm(observation_residuals(
            rot, cen, pts, cam[still], pt[still], b[still], tangent_bases(b[still]))[0], axis=1),
            2.0 * np.tan(0.5 * np.deg2rad(params.huber_deg)))
        cam, pt, b = cam[moving], pt[moving], b[moving]
        bases = tangent_bases(b)
    m_sel = len(moving)
    sel = slice(0, m_sel)
    cs = slot[cam[sel]]
    sum_cam = _SegmentSum(cs, n_free)
    sum_pt = _SegmentSum(pt, n_pt)

    def cost(rot_, cen_, pts_):
        r, p_cam = observation_residuals(rot_, cen_, pts_, cam, pt, b, bases)
        c = _huber_cost(np.linalg.norm(r, axis=1), k_huber) + still_cost
        if scale_pair:
            c += 0.5 * (scale_w * (np.linalg.norm(cen_[scale_pair[0]] - cen_[scale_pair[1]]) - d0)) ** 2
        return c, (r, p_cam)

    et = np.swapaxes(bases, 1, 2)                                       # (m,2,3)
    flip = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])            # [A | −B]: the centre part's sign

    def normal_equations(state):
        """Blocks of JᵀWJ and JᵀWr at the current estimate (δ is a right perturbation, J_r(0) = I).

        An observation's camera Jacobian is [A | −B], A = ∂r/∂δ_rot and B = ∂r/∂X its point
        Jacobian: every block of JᵀWJ and JᵀWr it adds is a block of one 7×7 product
        [A B r]ᵀ w [A B r] (one batched matmul; numpy's cost is per matrix, not per entry)."""
        r, p_cam = state
        n = np.linalg.norm(p_cam, axis=1)
        ph = p_cam / n[:, None]
        b_ph = np.sum(b * ph, axis=1)
        den = 1.0 + b_ph
        # ∂r/∂P in closed form (r = 2Eᵀp̂/(1 + bᵀp̂), p̂ = P/‖P‖): outer products, no batched matmul
        et_ph = np.einsum("mki,mi->mk", et, ph)                          # Eᵀp̂
        tang_b = b - b_ph[:, None] * ph                                  # (I − p̂p̂ᵀ) b
        dr_dp = (et - et_ph[:, :, None] * ph[:, None, :]
                 - (et_ph / den[:, None])[:, :, None] * tang_b[:, None, :]) * (2.0 / (den * n))[:, None, None]
        w = _huber_weights(np.linalg.norm(r, axis=1), k_huber)
        jac = np.empty((len(r), 2, 7))
        # A = ∂r/∂δ = ∂r/∂P·[P]×, row by row a·[P]× = a × P
        q = p_cam[:, None, :]
        jac[..., 0] = dr_dp[..., 1] * q[..., 2] - dr_dp[..., 2] * q[..., 1]
        jac[..., 1] = dr_dp[..., 2] * q[..., 0] - dr_dp[..., 0] * q[..., 2]
        jac[..., 2] = dr_dp[..., 0] * q[..., 1] - dr_dp[..., 1] * q[..., 0]
        # B = ∂r/∂X = ∂r/∂P·Rᵀ, the three terms of each row broadcast (not a 2×3·3×3 matmul each)
        rc = rot[cam]
        jac[..., 3:6] = (dr_dp[:, :, None, 0] * rc[:, None, :, 0] + dr_dp[:, :, None, 1] * rc[:, None, :, 1]
                         + dr_dp[:, :, None, 2] * rc[:, None, :, 2])
        jac[..., 6] = r
        h = np.swapaxes(jac, 1, 2) @ (w[:, None, None] * jac)          # (m,7,7)
        per_cam = sum_cam(h[sel])                                        # (C,7,7)
        u = per_cam[:, :6, :6] * (flip[:, None] * flip[None, :])
        gc = per_cam[:, :6, 6] * flip
        if not optimise_points and not scale_pair:
            return u, gc, None, None, None   # cameras are independent: keep the 6×6 blocks
        per_pt = sum_pt(h)                                               # (P,7,7)
        v = per_pt[:, 3:6, 3:6]
        gp = per_pt[:, 3:6, 6]
        wblk = h[sel, :6, 3:6] * flip[None, :, None]                     # (m_sel,6,3): [A | −B]ᵀ w B
        u_full = _block_diag(u)
        gc = gc.ravel()
        if scale_pair:
            i, j = scale_pair
            diff = cen[j] - cen[i]
            g = scale_w * diff / max(np.linalg.norm(diff), 1e-12)
            row = np.zeros(6 * n_free)
            for k, sign in ((j, 1.0), (i, -1.0)):
                if slot[k] >= 0:
                    row[6 * slot[k] + 3: 6 * slot[k] + 6] = sign * g
            res_s = scale_w * (np.linalg.norm(diff) - d0)
            u_full = u_full + np.outer(row, row)
            gc = gc + row * res_s
        return u_full, gc, v, gp.ravel(), wblk

    def apply(dc, dp):
        rot_, cen_, pts_ = rot, cen.copy(), pts
        if n_free:
            dc = dc.reshape(-1, 6)
            rot_ = rot.copy()
            rot_[free] = rot[free] @ rotation_from_rotvec(dc[:, :3])
            cen_[free] = cen[free] + dc[:, 3:]
        if optimise_points:
            pts_ = pts + dp.reshape(-1, 3)
        return rot_, cen_, pts_

    c_cur, state = cost(rot, cen, pts)
    initial = c_cur
    lam = 1e-4
    it = 0
    message = "stopped at max_iterations"
    eye3 = np.eye(3)[None]
    for it in range(1, params.max_iterations + 1):
        u, gc, v, gp, wblk = normal_equations(state)
        coupled = wblk is not None
        # Points are eliminated once per iteration with a small fixed damping; the LM trials
        # below damp only the camera system, so a rejected step costs one solve, not a new Schur.
        if coupled and optimise_points:
            vinv = np.linalg.inv(v + POINT_DAMPING * np.maximum(v * eye3, 1e-12 * eye3))
            s0, rhs, w_t = schur.reduce(u, gc, gp, vinv, wblk)
        elif coupled:
            s0, rhs = u, -gc
        improved, rel = False, 0.0
        for _ in range(12):
            try:
                if not coupled:   # independent cameras: batched 6×6 solves
                    diag = np.maximum(np.einsum("cii->ci", u), 1e-12)
                    dc = np.linalg.solve(u + lam * diag[:, :, None] * np.eye(6)[None],
                                         -gc[..., None])[..., 0].ravel()
                elif n_free:
                    dc = np.linalg.solve(s0 + lam * np.diag(np.maximum(np.diag(u), 1e-12)), rhs)
                else:
                    dc = np.zeros(0)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            dp = None
            if optimise_points and coupled:
                dp = np.einsum("pij,pj->pi", vinv, -gp.reshape(-1, 3) - w_t(dc)).ravel()
            cand = apply(dc, dp)
            c_new, state_new = cost(*cand)
            if np.isfinite(c_new) and c_new < c_cur:
                rel = (c_cur - c_new) / max(c_cur, 1e-300)
                rot, cen, pts = cand
                c_cur, state = c_new, state_new
                lam = max(lam / 4, 1e-10)
                improved = True
                break
            lam *= 8
        if not improved:
            message = "converged (no further decrease)"
            break
        if rel < params.relative_tolerance:
            message = "converged"
            break
    if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(cen)) and np.all(np.isfinite(pts))):
        raise FloatingPointError("bundle adjustment diverged (non-finite parameters)")
    err = observation_errors(rot, cen, pts, cam_all, pt_all, b_all)
    return BundleResult(rot, cen, pts, err, initial, c_cur, it, message)


def robust_bundle_adjust(rotations, centres, points, cam, pt, bearings,
                         params: BundleParams | None = None, rounds: int = 2, **kw) -> BundleResult:
    """Bundle adjustment that drops gross outliers between rounds.

    Huber bounds an outlier's pull but does not remove it; observations whose error exceeds
    ``max_point_error_deg`` after a round are left out of the next one, until a round leaves out
    fewer than ``robust_min_dropped`` of them.
    """
    params = params or BundleParams()
    keep = np.ones(len(cam), bool)
    rot, cen, pts = rotations, centres, points
    initial = None
    for _ in range(rounds):
        res = bundle_adjust(rot, cen, pts, cam[keep], pt[keep], bearings[keep], params, **kw)
        initial = res.initial_cost if initial is None else initial
        rot, cen, pts = res.rotations, res.centres, res.points
        err = observation_errors(rot, cen, pts, cam, pt, bearings)
        new_keep = keep & (err <= np.deg2rad(params.max_point_error_deg))
        dropped = int(keep.sum() - new_keep.sum())
        if dropped == 0:
            break
        keep = new_keep
        if dropped < params.robust_min_dropped * len(cam):
            break   # so few left out cannot move the solution: no further round
    res.errors_rad = observation_errors(rot, cen, pts, cam, pt, bearings)
    res.initial_cost = initial
    res.inliers = keep
    return res


SCHUR_CHUNK_BYTES = 64 << 20
SCHUR_BANDS = 6
"""Points are grouped by the (first, last) camera that sees them, each range cut in this many
bands: a group's products only span the camera rows and columns its points are seen from."""


class _SchurLayout:
    """Where each observation's 6×3 block lands in the dense (camera range, point group)
    matrices of S = U − W V⁻¹ Wᵀ: fixed for a solve, so worked out once, not every iteration.

    Points are grouped by the first and last camera (free slot) that sees them, and a group's
    block only spans those cameras' rows: a track seen by a few consecutive keyframes adds a
    small product to a diagonal block of S instead of a full-width one (a keyframe BA's S is
    banded, but for loops and long tracks). Dense BLAS products per group: denser than a sparse
    product needs, but for the camera counts of a keyframe BA (≤ a few hundred) an order of
    magnitude faster than scipy's. ``order``: the observations sorted by group, the order
    :meth:`reduce` takes their blocks in (each group's a contiguous slice).
    """

    def __init__(self, cam_slot: np.ndarray, pt_obs: np.ndarray, n_free: int, n_pt: int):
        self.nc = 6 * n_free
        self.n_pt = n_pt
        self.chunks = []
        self.order = np.arange(len(pt_obs))
        if len(pt_obs) == 0 or n_free == 0:
            return
        lo = np.full(n_pt, n_free, np.int64)
        hi = np.full(n_pt, -1, np.int64)
        np.minimum.at(lo, pt_obs, cam_slot)
        np.maximum.at(hi, pt_obs, cam_slot)
        band = max(1, -(-n_free // SCHUR_BANDS))
        seen = np.flatnonzero(hi >= 0)
        key = (lo[seen] // band) * (n_free // band + 1) + hi[seen] // band
        key_order = np.argsort(key, kind="stable")
        by_key = seen[key_order]
        groups = np.split(by_key, np.flatnonzero(np.diff(key[key_order])) + 1)
        pieces = []
        for g in groups:
            c0, c1 = int(lo[g].min()), int(hi[g].max()) + 1
            per = max(1, int(SCHUR_CHUNK_BYTES // (8 * 6 * (c1 - c0) * 3 * 2)))
            pieces += [(c0, c1, g[i:i + per]) for i in range(0, len(g), per)]
        piece_of = np.full(n_pt, -1, np.int64)
        rank = np.zeros(n_pt, np.int64)
        for k, (_, _, pts) in enumerate(pieces):
            piece_of[pts] = k
            rank[pts] = np.arange(len(pts))
        self.order = order = np.argsort(piece_of[pt_obs], kind="stable")
        bounds = np.searchsorted(piece_of[pt_obs][order], np.arange(len(pieces) + 1))
        for k, (c0, c1, pts) in enumerate(pieces):
            o = order[bounds[k]:bounds[k + 1]]
            # flat index of entry (6·(slot − c0) + i, 3·rank + j) of a (6(c1 − c0), 3·len(pts))
            # array; each (camera, point) pair occurs once, so plain assignment is a sum
            rows = 6 * (cam_slot[o] - c0)[:, None, None] + np.arange(6)[None, :, None]
            cols = 3 * rank[pt_obs[o]][:, None, None] + np.arange(3)[None, None, :]
            self.chunks.append((6 * c0, 6 * c1, pts, int(bounds[k]), int(bounds[k + 1]),
                                (rows * (3 * len(pts)) + cols).ravel()))

    def reduce(self, u, gc, gp, vinv, wblk):
        """S, its right-hand side −gc + W V⁻¹ gp, and ``w_t(dc)``: Wᵀ·dc per point (P, 3).

        ``wblk``: the observations' 6×3 blocks in :attr:`order`; ``vinv``: (P, 3, 3) blocks."""
        s = u.copy()
        rhs = -gc.copy()
        gp = gp.reshape(-1, 3)
        dense = []
        for r0, r1, pts, o0, o1, flat in self.chunks:
            nr, npc = r1 - r0, len(pts)
            wd = np.zeros((nr, npc, 3))
            wd.reshape(-1)[flat] = wblk[o0:o1].reshape(-1)
            # W·V⁻¹ point by point (one 3×3 product per point of the group, for every row)
            y = np.matmul(wd.transpose(1, 0, 2), vinv[pts]).transpose(1, 0, 2).reshape(nr, 3 * npc)
            wd = wd.reshape(nr, 3 * npc)
            s[r0:r1, r0:r1] -= y @ wd.T
            rhs[r0:r1] += y @ gp[pts].reshape(-1)
            dense.append(wd)

        def w_t(dc):
            out = np.zeros((self.n_pt, 3))
            for (r0, r1, pts, *_), wd in zip(self.chunks, dense):
                out[pts] = (dc[r0:r1] @ wd).reshape(-1, 3)
            return out

        return s, rhs, w_t


def _block_diag(blocks: np.ndarray):
    """Block-diagonal matrix of (P,k,k) blocks: dense for the camera system, sparse otherwise."""
    p, k, _ = blocks.shape
    if k == 6:
        out = np.zeros((6 * p, 6 * p))
        for i in range(6):
            for j in range(6):
                out[np.arange(p) * 6 + i, np.arange(p) * 6 + j] = blocks[:, i, j]
        return out
    rows = (np.arange(p)[:, None, None] * k + np.arange(k)[None, :, None]).repeat(k, 2)
    cols = (np.arange(p)[:, None, None] * k + np.arange(k)[None, None, :]).repeat(k, 1)
    return sp.csr_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(k * p, k * p))
