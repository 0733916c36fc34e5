"""Lighting-quality metrics for recovered HDR environment maps (world up = +y, docs/conventions.md).

Everything works on linear equirect maps ``(H, W, 3)`` with an arbitrary but consistent scale, and
is scale-invariant where it says so. All integrals are sums over pixels with solid-angle weights

    dω(row j) = (2π / W) · (π / H) · cos φ_j ,   φ_j = π/2 − π (j + 0.5) / H           (Σ dω ≈ 4π)

Renders (both at a reduced map resolution, see :func:`downsample_env`):

- **diffuse sphere** (Lambertian, albedo 1/π·π = irradiance):   E(n) = Σ_ω L(ω) · max(0, n·ω) · dω
- **glossy sphere** (normalised Phong lobe about the mirror direction r = 2(n·v)n − v):
  G(n) = Σ_ω L(ω) · (s + 1)/(2π) · max(0, r·ω)^s · dω, exponent ``s`` (default 64, ≈ 17° FWHM)

for the normals ``n`` of a sphere seen by an orthographic viewer, on an ``n × n`` pixel grid inside
the disc, from each of the yaw angles in ``views`` (default: the viewer in front of the camera and
behind it, so together the two sphere images cover every normal direction). View direction ``v``
points from the sphere to the viewer and is horizontal.

- **scale-invariant RMSE**: α = ⟨est, gt⟩ / ⟨est, est⟩ (least-squares scalar fit of est to gt), then
  ``si_rmse = sqrt(mean((α·est − gt)²)) / mean(gt)`` over all pixels and channels.
- **shadow share**: the share of the irradiance on an upward-facing (+y) ground patch that comes
  from the brightest 0.5 % of the upper hemisphere's solid angle (ranked by Rec.709 luminance):
  ``share = Σ_{top} Y(ω) ω_y dω / Σ_{ω_y>0} Y(ω) ω_y dω``. Ties at the threshold count
  fractionally, so a uniform sky gives exactly the solid-angle fraction 0.005 and a point light
  gives ≈ 1. It sets how dark shadows are (1 − share is the fill light left in a shadow).
"""
from __future__ import annotations

import functools

import numpy as np

from panocomp.engine.colour import LUMA
from panocomp.engine.geometry import pixel_grid_bearings, row_solid_angles

TOP_FRACTION = 0.005


def downsample_env(env: np.ndarray, width: int = 128) -> np.ndarray:
    """Solid-angle-weighted area average to (width/2, width, 3); keeps ∫L dω of every block."""
    import cv2

    env = np.asarray(env, np.float32)[..., :3]
    h, w = env.shape[:2]
    oh = width // 2
    if (h, w) == (oh, width):
        return env.astype(np.float32, copy=True)
    sa = row_solid_angles(w, h)[:, None].astype(np.float32)
    num = cv2.resize(env * sa[..., None], (width, oh), interpolation=cv2.INTER_AREA)
    den = cv2.resize(np.repeat(sa, w, axis=1), (width, oh), interpolation=cv2.INTER_AREA)
    return (num / np.maximum(den, 1e-30)[..., None]).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _sphere_normals(n: int, views: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """World normals and mirror directions (K, 3) of the sphere images, K = Σ pixels in the discs."""
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    inside = x * x + y * y < 1.0
    z = np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, 1.0))
    local = np.stack([x[inside], y[inside], z[inside]], axis=-1)      # viewer along local +z
    normals, mirrors = [], []
    for yaw in views:
        cy, sy = np.cos(yaw), np.sin(yaw)
        rot = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
        nrm = local @ rot.T
        v = rot @ np.array([0.0, 0.0, 1.0])
        r = 2.0 * (nrm @ v)[:, None] * nrm - v
        normals.append(nrm)
        mirrors.append(r)
    return np.concatenate(normals), np.concatenate(mirrors)


@functools.lru_cache(maxsize=8)
def sphere_kernels(width: int, n: int, views: tuple[float, ...], exponent: float) -> tuple[np.ndarray, np.ndarray]:
    """(diffuse, glossy) float32 matrices (K, width²/2) that render the sphere pixels of
    :func:`render_spheres` from a ``width``-wide map: a Lambertian and a normalised Phong lobe of
    ``exponent`` around the mirror direction, weighted by the map's solid angles."""
    h = width // 2
    d = pixel_grid_bearings(width, h).reshape(-1, 3)
    sa = np.repeat(row_solid_angles(width, h)[:, None], width, axis=1).reshape(-1)
    normals, mirrors = _sphere_normals(n, views)
    kd = np.maximum(normals @ d.T, 0.0) * sa
    kg = np.maximum(mirrors @ d.T, 0.0) ** exponent * ((exponent + 1.0) / (2.0 * np.pi)) * sa
    return kd.astype(np.float32), kg.astype(np.float32)


DEFAULT_VIEWS = (0.0, np.pi)


def render_spheres(env: np.ndarray, n: int = 32, views: tuple[float, ...] = DEFAULT_VIEWS,
                   exponent: float = 64.0, env_width: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """(diffuse, glossy) renders, each (K, 3) float64 over the sphere pixels of every view."""
    low = downsample_env(env, env_width).reshape(-1, 3).astype(np.float32)
    kd, kg = sphere_kernels(env_width, n, tuple(float(v) for v in views), float(exponent))
    return (kd @ low).astype(np.float64), (kg @ low).astype(np.float64)


def render_diffuse(env: np.ndarray, **kw) -> np.ndarray:
    return render_spheres(env, **kw)[0]


def render_glossy(env: np.ndarray, **kw) -> np.ndarray:
    return render_spheres(env, **kw)[1]


def si_rmse(est: np.ndarray, gt: np.ndarray) -> float:
    """Scale-invariant RMSE relative to mean(gt): best α·est fit to gt, then RMSE / mean(gt)."""
    est = np.asarray(est, np.float64).ravel()
    gt = np.asarray(gt, np.float64).ravel()
    mg = float(np.mean(gt))
    if not np.isfinite(mg) or mg <= 0.0:
        return 0.0 if np.allclose(est, 0.0) else 1.0
    ee = float(est @ est)
    alpha = float(est @ gt) / ee if ee > 0.0 else 0.0
    return float(np.sqrt(np.mean((alpha * est - gt) ** 2)) / mg)


def shadow_share(env: np.ndarray, fraction: float = TOP_FRACTION) -> float:
    """Share of upward-facing ground irradiance from the brightest ``fraction`` of the upper sky."""
    env = np.asarray(env, np.float64)[..., :3]
    h, w = env.shape[:2]
    hu = h // 2
    up = env[:hu]
    d = pixel_grid_bearings(w, h)[:hu]
    cos = np.maximum(d[..., 1], 0.0)
    sa = np.broadcast_to(row_solid_angles(w, h)[:, None][:hu], (hu, w))
    y = np.maximum(up @ LUMA, 0.0)
    if h % 2:  # the middle row straddles the horizon: half of it is sky
        y = np.concatenate([y, 0.5 * (env[hu:hu + 1] @ LUMA)], axis=0)
        cos = np.concatenate([cos, np.zeros((1, w))], axis=0)
        sa = np.concatenate([sa, np.zeros((1, w))], axis=0)
    y, cos, sa = y.ravel(), cos.ravel(), sa.ravel()
    contrib = y * cos * sa
    total = float(contrib.sum())
    if not np.isfinite(total) or total <= 0.0:
        return 0.0
    budget = fraction * float(sa.sum())
    order = np.argsort(-y, kind="stable")
    ys, ss, cs = y[order], sa[order], contrib[order]
    cum = np.cumsum(ss)
    k = int(np.searchsorted(cum, budget))          # first index whose cumulative Ω reaches the budget
    k = min(k, len(ys) - 1)
    t = ys[k]
    above = ys > t
    tie = ys == t
    om_above = float(ss[above].sum())
    om_tie = float(ss[tie].sum())
    frac_tie = 0.0 if om_tie <= 0.0 else min(max((budget - om_above) / om_tie, 0.0), 1.0)
    top = float(cs[above].sum()) + frac_tie * float(cs[tie].sum())
    return float(min(max(top / total, 0.0), 1.0))


def lighting_errors(est: np.ndarray, gt: np.ndarray, **kw) -> dict:
    """diffuse / glossy si-RMSE and the shadow-share error |share(est) − share(gt)|."""
    de, ge = render_spheres(est, **kw)
    dg, gg = render_spheres(gt, **kw)
    s_est, s_gt = shadow_share(est), shadow_share(gt)
    return {"diffuse_si_rmse": si_rmse(de, dg), "glossy_si_rmse": si_rmse(ge, gg),
            "shadow_share_est": s_est, "shadow_share_gt": s_gt,
            "shadow_share_error": abs(s_est - s_gt)}
