"""Nine-coefficient (order-2) spherical-harmonic irradiance of an equirect HDR map.

Ramamoorthi & Hanrahan, "An Efficient Representation for Irradiance Environment Maps" (2001):
project the radiance ``L(ω)`` onto the real SH basis ``Y_lm`` (l ≤ 2) with exact per-pixel solid
angles, then the irradiance on a surface with unit normal ``n`` is

    E(n) = Σ_lm Â_l · L_lm · Y_lm(n),   Â_0 = π,  Â_1 = 2π/3,  Â_2 = π/4

(``E(n) = ∫ L(ω) max(0, n·ω) dω``; a Lambertian surface of albedo ρ then has radiance ρ·E/π).
The basis is written in the frame of the map's bearings (docs/conventions.md: x right, y up, z
backward; a stabilised probe is in the world frame, y up). Order of the 9 coefficients:
``Y00, Y1−1 (∝y), Y10 (∝z), Y11 (∝x), Y2−2 (∝xy), Y2−1 (∝yz), Y20 (∝3z²−1), Y21 (∝xz), Y22 (∝x²−y²)``.
Everything is vectorised numpy, float64 internally.
"""
from __future__ import annotations

import numpy as np

from panocomp.engine.geometry import pixel_grid_bearings, row_solid_angles

#: Cosine-lobe convolution constants Â_l per coefficient (Ramamoorthi–Hanrahan eq. 8).
COSINE_LOBE = np.array([np.pi] + [2.0 * np.pi / 3.0] * 3 + [np.pi / 4.0] * 5)

_C0 = 0.282094791773878   # 1 / (2√π)
_C1 = 0.488602511902920   # √3 / (2√π)
_C2 = 1.092548430592079   # √15 / (2√π)
_C3 = 0.315391565252520   # √5 / (4√π)
_C4 = 0.546274215296040   # √15 / (4√π)


def sh_basis(dirs) -> np.ndarray:
    """Real SH basis (…, 9) at unit directions (…, 3)."""
    d = np.asarray(dirs, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([
        np.full_like(x, _C0),
        _C1 * y, _C1 * z, _C1 * x,
        _C2 * x * y, _C2 * y * z, _C3 * (3.0 * z * z - 1.0), _C2 * x * z, _C4 * (x * x - y * y),
    ], axis=-1)


def _check_map(img) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] < 3 or a.shape[0] < 2 or a.shape[1] < 2:
        raise ValueError(f"expected an (H, W, 3) equirect map, got shape {a.shape}")
    a = a[..., :3].astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError("environment map contains NaN or inf")
    return a


def project_sh9(img) -> np.ndarray:
    """SH coefficients (9, 3) of a linear RGB equirect map, solid-angle weighted."""
    a = _check_map(img)
    h, w = a.shape[:2]
    basis = sh_basis(pixel_grid_bearings(w, h))                    # (H, W, 9)
    weighted = a * row_solid_angles(w, h)[:, None, None]               # (H, W, 3)
    return np.einsum("hwk,hwc->kc", basis, weighted)


def irradiance_sh9(coeffs, normals) -> np.ndarray:
    """Irradiance E(n) (…, 3) for unit normals (…, 3) from SH coefficients (9, 3)."""
    c = np.asarray(coeffs, dtype=np.float64)
    if c.shape != (9, 3):
        raise ValueError(f"expected (9, 3) SH coefficients, got {c.shape}")
    return sh_basis(normals) @ (COSINE_LOBE[:, None] * c)


def radiance_sh9(coeffs, dirs) -> np.ndarray:
    """The band-limited radiance Σ L_lm Y_lm(ω) (…, 3) the coefficients represent."""
    c = np.asarray(coeffs, dtype=np.float64)
    return sh_basis(dirs) @ c


def irradiance_map(coeffs, width: int, height: int) -> np.ndarray:
    """(H, W, 3) float32 equirect map of E(n) for the normal of every pixel centre."""
    return irradiance_sh9(coeffs, pixel_grid_bearings(width, height)).astype(np.float32)


def rotate_sh9(coeffs, rotation) -> np.ndarray:
    """Coefficients of the map rotated so that a direction d of the old map appears at R·d.

    Exact for order 2 (each band is a 2l+1-dimensional representation): solved by least squares on
    a fixed set of directions instead of closed-form Wigner matrices.
    """
    r = np.asarray(rotation, dtype=np.float64)
    c = np.asarray(coeffs, dtype=np.float64)
    rng = np.random.default_rng(12345)
    d = rng.normal(size=(64, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # new(R d) = old(d)  ⇒  Y(R d) · c_new = Y(d) · c_old
    a = sh_basis(d @ r.T)
    b = sh_basis(d) @ c
    return np.linalg.lstsq(a, b, rcond=None)[0]


_SH_CHECK_DIRS = 256         # directions where the irradiance left after taking a light out must stay ≥ 0


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    y = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - y * y)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=-1)


def without_light(sh9: np.ndarray, direction: np.ndarray, irradiance: np.ndarray) -> np.ndarray:
    """SH9 radiance coefficients with a distant light of ``irradiance`` from ``direction`` taken
    out (a delta's coefficients are E · Y_lm(d)); never more than leaves every irradiance ≥ 0."""
    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    light = np.asarray(irradiance, np.float64)[None, :] * sh_basis(d)[:, None]          # (9, 3)
    dirs = _fibonacci_sphere(_SH_CHECK_DIRS)
    have, take = irradiance_sh9(sh9, dirs), irradiance_sh9(light, dirs)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(take > 1e-12, np.maximum(have, 0.0) / take, np.inf)
    return np.asarray(sh9, np.float64) - min(1.0, float(ratio.min())) * light


__all__ = ["COSINE_LOBE", "without_light", "sh_basis", "project_sh9", "irradiance_sh9", "radiance_sh9",
           "irradiance_map", "rotate_sh9"]
