"""The ground plane under the camera path: up direction, camera height and metric scale.

RANSAC over sparse points. Automatic mode looks for the dominant plane *below* the cameras: its
normal must point within ``max_tilt_deg`` of the cameras' mean up axis, and every camera must lie
on its upper side. The floor is often a small share of the points (a room's walls and ceiling hold
most of them), so the triples are drawn from the points below the cameras, hypotheses are scored by
MSAC (truncated squared distance, not an inlier count, which rewards planes that graze the
floor-wall corners), and the best few are refined by iterated least squares on their inliers
(local optimisation). :class:`GroundPlane` says how much the result can be trusted: how many
inliers, how close to the plane and how far they spread (the inlier count decides, see
lighting/levelling.py: a standard error from the scatter proved far too optimistic for SfM points).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from panocomp.engine.errors import InputError

MAX_TILT_DEG = 45.0
ITERATIONS = 2000
LO_CANDIDATES = 5        # hypotheses refined by local optimisation
LO_ROUNDS = 6
MIN_FLOOR_POINTS = 30   # fewer inliers than this: the plane is not trusted (see lighting/levelling.py)
COLLINEAR_RATIO = 0.01   # minor/major spread of a selection below which it is a line, not a plane


@dataclass
class GroundPlane:
    normal: np.ndarray
    """Unit normal pointing up (towards the cameras)."""
    offset: float
    """Plane: normal·x + offset = 0."""
    inliers: np.ndarray
    camera_height: float
    """Median height of the camera centres above the plane (same unit as the points)."""
    rms: float = 0.0
    """RMS distance of the inliers from the plane."""
    spread: float = 0.0
    """Standard deviation of the inliers along their narrower in-plane axis (how wide the floor is)."""

    def height_of(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, np.float64) @ self.normal + self.offset

    def to_dict(self) -> dict:
        return {"normal": self.normal.tolist(), "offset": self.offset,
                "inliers": int(self.inliers.sum()), "camera_height": self.camera_height,
                "rms": self.rms, "spread": self.spread}


def _plane_svd(p: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    c = p.mean(0)
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    return vt[2], float(-vt[2] @ c), s


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (normal, offset); raises InputError for < 3, collinear or nearly collinear
    points (their spread across the line under 1 % of the spread along it: the tilt about the line
    is then decided by noise)."""
    p = np.asarray(points, np.float64)
    if len(p) < 3 or not np.all(np.isfinite(p)):
        raise InputError(f"a plane needs at least 3 finite points, got {len(p)}")
    n, d, s = _plane_svd(p)
    if s[1] <= COLLINEAR_RATIO * max(s[0], 1e-300):
        raise InputError("the selected points lie on (or very near) one line, so the plane's tilt "
                         "about that line is undetermined; select points spread across the floor")
    return n, d


def plane_quality(p: np.ndarray, normal: np.ndarray, offset: float) -> tuple[float, float]:
    """(rms distance, in-plane minor-axis spread) of the points ``p`` on the plane."""
    r = p @ normal + offset
    _, _, s = _plane_svd(p)
    return float(np.sqrt(np.mean(r * r))), float(s[1] / np.sqrt(len(p)))


def _orient(n: np.ndarray, d: np.ndarray, cams: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flip each (n, d) so that the median camera is on its positive side."""
    side = np.median(cams @ n.T + d, axis=0)
    flip = np.where(side < 0, -1.0, 1.0)
    return n * flip[:, None], d * flip


def _msac(p: np.ndarray, n: np.ndarray, d: np.ndarray, thr: float, chunk: int = 64) -> np.ndarray:
    """Truncated squared distances of the points to each plane, summed (in place, in chunks of
    planes that stay in cache: the same sums as the plain expression, at half its time)."""
    cost = np.empty(len(n))
    for k in range(0, len(n), chunk):
        r = p @ n[k:k + chunk].T
        r += d[k:k + chunk]
        np.abs(r, out=r)
        np.minimum(r, thr, out=r)
        np.square(r, out=r)
        cost[k:k + chunk] = r.sum(axis=0)
    return cost


def fit_ground_plane(points: np.ndarray, camera_centres: np.ndarray, camera_up: np.ndarray | None = None,
                     threshold: float | None = None, seed: int = 0) -> GroundPlane:
    """Dominant plane below the camera path (or through a user selection when few points)."""
    p = np.asarray(points, np.float64)
    p = p[np.all(np.isfinite(p), axis=1)]
    cams = np.asarray(camera_centres, np.float64).reshape(-1, 3)
    if len(p) < 3:
        raise InputError(f"a ground plane needs at least 3 points, got {len(p)}")
    scale = float(np.median(np.linalg.norm(p - np.median(p, 0), axis=1))) or 1.0
    thr = threshold if threshold is not None else 0.01 * scale
    up = None if camera_up is None else np.asarray(camera_up, np.float64) / np.linalg.norm(camera_up)
    pool = p
    if up is not None:                      # the floor is below every camera: sample there
        below = p @ up < float(np.min(cams @ up))
        if below.sum() >= 3:
            pool = p[below]
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(pool), (ITERATIONS, 3))
    a, b, c = pool[idx[:, 0]], pool[idx[:, 1]], pool[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-12 * scale * scale
    n = n[good] / norm[good, None]
    d = -np.sum(n * a[good], axis=1)
    n, d = _orient(n, d, cams)

    def admissible(n_, d_):
        ok = np.all(cams @ n_.T + d_ > 0, axis=0)
        if up is not None:
            ok &= n_ @ up >= np.cos(np.deg2rad(MAX_TILT_DEG))
        return ok

    ok = admissible(n, d)
    if not ok.any():
        raise InputError("no plane below the camera path was found among the points")
    n, d = n[ok], d[ok]
    cost = _msac(p, n, d, thr)
    best_n, best_d, best_cost = None, 0.0, np.inf
    for i in np.argsort(cost)[:LO_CANDIDATES]:
        ni, di, ci = n[i], float(d[i]), float(cost[i])
        for _ in range(LO_ROUNDS):                  # local optimisation: refit on the inliers
            inl = np.abs(p @ ni + di) < thr
            if inl.sum() < 3:
                break
            m, e, s = _plane_svd(p[inl])
            if s[1] <= COLLINEAR_RATIO * s[0]:
                break
            (m,), (e,) = _orient(m[None], np.array([e]), cams)
            if not admissible(m[None], np.array([e]))[0]:
                break
            c2 = float(_msac(p, m[None], np.array([e]), thr)[0])
            if c2 >= ci:
                break
            ni, di, ci = m, float(e), c2
        if ci < best_cost:
            best_n, best_d, best_cost = ni, di, ci
    inl = np.abs(p @ best_n + best_d) < thr
    heights = cams @ best_n + best_d
    rms, spread = plane_quality(p[inl], best_n, best_d) if inl.sum() >= 4 else (0.0, 0.0)
    return GroundPlane(best_n, float(best_d), inl, float(np.median(heights)), rms, spread)
