"""Relative pose of two spherical cameras from bearing correspondences (paper Sec. 3.2).

Convention: ``(R, t)`` maps camera-2 coordinates into camera-1 coordinates, ``X₁ = R·X₂ + t``; ``t`` is
camera 2's centre seen from camera 1 (unit length, or zero for a rotation-only result). The essential
matrix is ``E = [t]× R`` so that ``b₁ᵀ E b₂ = 0``. Bearings are unit vectors from
``engine.geometry`` and need no other conditioning: they already span the sphere isotropically.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from panocomp.engine.geometry import angular_distance

from .params import TwoViewParams
from .triangulation import chord_errors_two_view, midpoint_two_view


@dataclass
class TwoViewResult:
    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray
    """(N,) bool: correspondences consistent with the chosen model."""
    points: np.ndarray
    """(N,3) triangulated points in camera-1 coordinates (NaN where not triangulated)."""
    point_ok: np.ndarray
    """(N,) bool: inlier, finite, in front of both cameras and ε_e ≤ max_eps_e."""
    rotation_only: bool
    parallax_deg: float
    message: str = ""

    @property
    def inlier_ratio(self) -> float:
        return float(np.mean(self.inliers)) if len(self.inliers) else 0.0


# --- models --------------------------------------------------------------------------------------

def _project_essential(e: np.ndarray) -> np.ndarray:
    """Nearest essential matrix: singular values (1, 1, 0)."""
    u, _, vt = np.linalg.svd(e)
    return u @ (np.array([1.0, 1.0, 0.0])[..., :, None] * vt)


def essential_from_bearings(b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """Eight-point (or more) essential matrix on bearings, rank 2 enforced; batched over leading axes.

    ``b1``, ``b2``: (..., N, 3) with N ≥ 8.
    """
    a = (b1[..., :, :, None] * b2[..., :, None, :]).reshape(b1.shape[:-1] + (9,))
    if a.shape[-2] > 9:
        # normal equations keep the batch small; the 9×9 eigenproblem is well conditioned on the sphere
        ata = np.swapaxes(a, -1, -2) @ a
        _, vecs = np.linalg.eigh(ata)
        e = vecs[..., :, 0]
    else:
        _, _, vt = np.linalg.svd(a, full_matrices=True)
        e = vt[..., -1, :]
    return _project_essential(e.reshape(e.shape[:-1] + (3, 3)))


def epipolar_angle(e: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """Symmetric angular distance (radians) of each pair to its epipolar great circles.

    ``e`` (..., 3, 3) broadcasts against bearings (N, 3): result (..., N).
    """
    n1 = np.einsum("...ij,nj->...ni", e, b2)   # normal of b1's epipolar plane
    n2 = np.einsum("...ji,nj->...ni", e, b1)   # normal of b2's epipolar plane
    s1 = np.abs(np.sum(n1 * b1, -1)) / np.maximum(np.linalg.norm(n1, axis=-1), 1e-300)
    s2 = np.abs(np.sum(n2 * b2, -1)) / np.maximum(np.linalg.norm(n2, axis=-1), 1e-300)
    return np.arcsin(np.clip(np.maximum(s1, s2), 0.0, 1.0))


def rotation_from_bearings(b1: np.ndarray, b2: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Kabsch: the rotation R minimising Σ‖b₁ − R b₂‖² (batched over leading axes)."""
    w = np.ones(b1.shape[:-1]) if weights is None else weights
    m = np.einsum("...n,...ni,...nj->...ij", w, b1, b2)
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    fix = np.ones(u.shape[:-2] + (3,))
    fix[..., 2] = d
    return (u * fix[..., None, :]) @ vt


def decompose_essential(e: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four (R, t) with E ∝ [t]× R (Hartley & Zisserman 9.6.2)."""
    u, _, vt = np.linalg.svd(e)
    if np.linalg.det(u) < 0:
        u = -u
    if np.linalg.det(vt) < 0:
        vt = -vt
    w = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    t = u[:, 2]
    return [(u @ w @ vt, t), (u @ w @ vt, -t), (u @ w.T @ vt, t), (u @ w.T @ vt, -t)]


ROTATION_RANSAC_CAP = 128
"""Samples of the rotation-only RANSAC at most (see estimate_relative_pose)."""


# --- RANSAC --------------------------------------------------------------------------------------

def _ransac_iterations(ratio: float, sample: int, confidence: float, cap: int) -> int:
    ratio = min(max(ratio, 1e-6), 1.0 - 1e-12)
    denom = np.log(1.0 - ratio**sample)
    return int(min(cap, np.ceil(np.log(1.0 - confidence) / denom))) if denom < 0 else 1


def _ransac(fit, inliers_of, n: int, sample: int, params: TwoViewParams, rng, batch: int = 64,
            cap: int | None = None):
    """Batched RANSAC: ``fit(idx (K,s)) -> models``, ``inliers_of(models) -> (K,N) bool``."""
    best_inl = np.zeros(n, bool)
    best_count = -1
    cap = params.ransac_iterations if cap is None else min(cap, params.ransac_iterations)
    done, needed = 0, cap
    while done < needed:
        k = min(batch, needed - done)
        # distinct indices per sample: the first `sample` of a random partition (O(n), not a sort)
        idx = np.argpartition(rng.random((k, n)), sample - 1, axis=1)[:, :sample] if n < 4096 else \
            rng.integers(0, n, (k, sample))
        inl = inliers_of(fit(idx))
        counts = inl.sum(1)
        j = int(np.argmax(counts))
        if counts[j] > best_count:
            best_count, best_inl = int(counts[j]), inl[j]
            needed = max(min(needed, _ransac_iterations(best_count / n, sample,
                                                        params.ransac_confidence, cap)), 32)
        done += k
    return best_inl


def _epipolar_inliers(e, b1, b2, thr):
    """Cheap inlier test equivalent to ``epipolar_angle < thr`` (sines, no arcsin).

    The normals stay (models, 3, N): one matmul per model, and the products over the three
    coordinates are sums of three contiguous rows, not reductions over a length-3 last axis."""
    n1 = e @ b2.T                                          # normals of b1's epipolar planes
    n2 = np.swapaxes(e, -1, -2) @ b1.T
    s2 = np.sin(thr) ** 2
    a = _dot3(n1, b1.T) ** 2 < s2 * _dot3(n1, n1)
    return a & (_dot3(n2, b2.T) ** 2 < s2 * _dot3(n2, n2))


def _dot3(x, y):
    """Σ_i x[..., i, :]·y[..., i, :] over the three coordinates (axis −2)."""
    return x[..., 0, :] * y[..., 0, :] + x[..., 1, :] * y[..., 1, :] + x[..., 2, :] * y[..., 2, :]


def _refine_essential(b1, b2, inl, thr):
    e = essential_from_bearings(b1[inl], b2[inl])
    for _ in range(3):
        new = epipolar_angle(e, b1, b2) < thr
        if new.sum() < 8 or np.array_equal(new, inl):
            break
        inl = new
        e = essential_from_bearings(b1[inl], b2[inl])
    return e, epipolar_angle(e, b1, b2) < thr


def _refine_rotation(b1, b2, inl, thr):
    r = rotation_from_bearings(b1[inl], b2[inl])
    for _ in range(3):
        new = angular_distance(b1, b2 @ r.T) < thr
        if new.sum() < 3 or np.array_equal(new, inl):
            break
        inl = new
        r = rotation_from_bearings(b1[inl], b2[inl])
    return r, angular_distance(b1, b2 @ r.T) < thr


def estimate_relative_pose(b1: np.ndarray, b2: np.ndarray, params: TwoViewParams | None = None,
                           rng: np.random.Generator | None = None) -> TwoViewResult:
    """Robust relative pose with model selection between rotation-only and general motion.

    Pure rotation and zero motion make the essential matrix degenerate (every t fits), so a
    rotation-only model is fitted too; when it explains the data as well and the rotation-compensated
    parallax is below ``rotation_only_parallax_deg`` the result is rotation-only (t = 0, no points).
    """
    params = params or TwoViewParams()
    rng = rng if rng is not None else np.random.default_rng(params.seed)
    b1 = np.asarray(b1, np.float64)
    b2 = np.asarray(b2, np.float64)
    n = len(b1)
    if b1.shape != b2.shape or b1.ndim != 2 or b1.shape[1] != 3:
        raise ValueError("bearings must be two (N,3) arrays")
    ok = np.all(np.isfinite(b1), 1) & np.all(np.isfinite(b2), 1)
    b1 = b1 / np.maximum(np.linalg.norm(b1, axis=1, keepdims=True), 1e-300)
    b2 = b2 / np.maximum(np.linalg.norm(b2, axis=1, keepdims=True), 1e-300)
    b1[~ok] = b2[~ok] = (0.0, 0.0, -1.0)
    nan_pts = np.full((n, 3), np.nan)
    thr = params.threshold_rad
    if ok.sum() < max(8, params.min_inliers):
        return TwoViewResult(np.eye(3), np.zeros(3), np.zeros(n, bool), nan_pts, np.zeros(n, bool),
                             True, 0.0, f"too few correspondences ({int(ok.sum())})")

    cos_thr = np.cos(thr)

    def rot_inliers(models):
        return ok & (_dot3(models @ b2.T, b1.T) > cos_thr)               # b₁ᵀ R b₂ per model

    # The rotation model only wins when it explains ≥ 95 % of what the essential matrix does, i.e.
    # at a high inlier ratio, where a 3-point RANSAC finishes in a few dozen samples: capping it
    # saves the full budget on every ordinary (translating) pair.
    inl_r = _ransac(lambda idx: rotation_from_bearings(b1[idx], b2[idx]), rot_inliers, n, 3, params, rng,
                    cap=ROTATION_RANSAC_CAP)
    r_rot, inl_r = _refine_rotation(b1, b2, inl_r & ok, thr)
    inl_r &= ok
    rot_residual = angular_distance(b1, b2 @ r_rot.T)
    inl_e = _ransac(lambda idx: essential_from_bearings(b1[idx], b2[idx]),
                    lambda models: ok & _epipolar_inliers(models, b1, b2, thr), n, 8, params, rng)
    if inl_e.sum() >= 8:
        e, inl_e = _refine_essential(b1, b2, inl_e & ok, thr)
        inl_e &= ok
    rotation_only = False
    if inl_e.sum() < params.min_inliers or inl_r.sum() >= 0.95 * inl_e.sum():
        parallax = float(np.rad2deg(np.median(rot_residual[inl_e | inl_r])))
        rotation_only = parallax < params.rotation_only_parallax_deg or inl_e.sum() < params.min_inliers
    if not rotation_only:
        best = None
        for r_c, t_c in decompose_essential(e):
            pts, valid = midpoint_two_view(b1[inl_e], b2[inl_e], r_c, t_c)
            eps = chord_errors_two_view(pts, b1[inl_e], b2[inl_e], r_c, t_c)
            good = valid & (eps <= params.max_eps_e)
            score = (int(good.sum()), -float(np.mean(np.where(valid, eps, 2.0))))
            if best is None or score > best[0]:
                best = (score, r_c, t_c)
        _, r_e, t_e = best
        parallax = float(np.rad2deg(np.median(angular_distance(b1[inl_e], b2[inl_e] @ r_e.T))))
        if parallax < params.rotation_only_parallax_deg:
            rotation_only = True
    if rotation_only:
        if inl_r.sum() < 3:
            return TwoViewResult(np.eye(3), np.zeros(3), np.zeros(n, bool), nan_pts,
                                 np.zeros(n, bool), True, 0.0, "no consistent motion found")
        parallax = float(np.rad2deg(np.median(rot_residual[inl_r])))
        return TwoViewResult(r_rot, np.zeros(3), inl_r, nan_pts, np.zeros(n, bool), True, parallax,
                             "rotation only: no measurable translation")
    points, valid = midpoint_two_view(b1, b2, r_e, t_e)
    eps = chord_errors_two_view(points, b1, b2, r_e, t_e)
    point_ok = inl_e & valid & (eps <= params.max_eps_e)
    points[~point_ok] = np.nan
    return TwoViewResult(r_e, t_e / np.linalg.norm(t_e), inl_e, points, point_ok, False, parallax)
