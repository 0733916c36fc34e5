"""The split-sum BRDF lookup table (Karis 2013; Filament's "DFG" term), computed here once and cached.

For GGX with the height-correlated Smith visibility ``V`` (Heitz 2014) and Schlick's Fresnel
``F = F0 + (1 − F0) · Fc``, ``Fc = (1 − V·H)^5``, the directional albedo of the specular lobe is
``F0 · A + B`` with

    A(N·V, r) = ∫ D · V · (1 − Fc) · N·L dω_L,     B(N·V, r) = ∫ D · V · Fc · N·L dω_L,

``α = r²`` (glTF's perceptual roughness ``r``). Each texel is a quasi-Monte-Carlo estimate with
GGX importance sampling of H (Hammersley points): ``4 · V · N·L · V·H / N·H`` per sample.
Texel (i, j) holds N·V = (i + ½)/n, r = (j + ½)/n, so a bilinear lookup at (N·V, r) is right.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from panocomp.engine.io import load_npz, save_npz

LUT_SIZE = 32
LUT_SAMPLES = 4096
LUT_VERSION = 1


def smith_ggx_correlated(n_v, n_l, alpha):
    """Height-correlated Smith visibility V = G / (4 N·L N·V) for GGX."""
    a2 = alpha * alpha
    gv = n_l * np.sqrt(n_v * n_v * (1.0 - a2) + a2)
    gl = n_v * np.sqrt(n_l * n_l * (1.0 - a2) + a2)
    return 0.5 / np.maximum(gv + gl, 1e-12)


def _hammersley(n: int) -> tuple[np.ndarray, np.ndarray]:
    i = np.arange(n, dtype=np.uint32)
    bits = i.copy()
    bits = ((bits << 16) | (bits >> 16)) & 0xFFFFFFFF
    bits = ((bits & 0x55555555) << 1) | ((bits & 0xAAAAAAAA) >> 1)
    bits = ((bits & 0x33333333) << 2) | ((bits & 0xCCCCCCCC) >> 2)
    bits = ((bits & 0x0F0F0F0F) << 4) | ((bits & 0xF0F0F0F0) >> 4)
    bits = ((bits & 0x00FF00FF) << 8) | ((bits & 0xFF00FF00) >> 8)
    return (i + 0.5) / n, bits.astype(np.float64) / 2.0**32


def split_sum_lut(size: int = LUT_SIZE, samples: int = LUT_SAMPLES) -> np.ndarray:
    """(size, size, 2) float32: [roughness row j, N·V column i] → (A, B)."""
    n_v = (np.arange(size) + 0.5) / size
    rough = (np.arange(size) + 0.5) / size
    e1, e2 = _hammersley(samples)
    out = np.zeros((size, size, 2))
    v = np.stack([np.sqrt(1.0 - n_v**2), np.zeros_like(n_v), n_v], axis=-1)     # (size, 3), N = +z
    for j, r in enumerate(rough):
        a = r * r
        cos_h = np.sqrt((1.0 - e1) / (1.0 + (a * a - 1.0) * e1))                # GGX sampling of θ_h
        sin_h = np.sqrt(1.0 - cos_h**2)
        phi = 2.0 * np.pi * e2
        h = np.stack([sin_h * np.cos(phi), sin_h * np.sin(phi), cos_h], axis=-1)  # (S, 3)
        v_h = v @ h.T                                                           # (size, S)
        n_l = 2.0 * v_h * h[None, :, 2] - v[:, 2:3]                             # L = 2(V·H)H − V
        ok = n_l > 0.0
        n_lc = np.where(ok, n_l, 0.0)
        g = 4.0 * smith_ggx_correlated(n_v[:, None], n_lc, a) * n_lc * np.maximum(v_h, 0.0) / h[None, :, 2]
        g = np.where(ok, g, 0.0)
        fc = (1.0 - np.clip(v_h, 0.0, 1.0)) ** 5
        out[j, :, 0] = np.mean(g * (1.0 - fc), axis=1)
        out[j, :, 1] = np.mean(g * fc, axis=1)
    return out.astype(np.float32)


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/panocomp`` (``~/.cache/panocomp``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "panocomp"


def load_split_sum_lut(cache_dir: str | os.PathLike | None = None) -> np.ndarray:
    """The table, read from the cache or computed once and written there (atomically)."""
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"brdf_lut_v{LUT_VERSION}_{LUT_SIZE}_{LUT_SAMPLES}.npz"
    if path.is_file():
        try:
            lut = load_npz(path)["lut"]
            if lut.shape == (LUT_SIZE, LUT_SIZE, 2) and np.all(np.isfinite(lut)):
                return lut.astype(np.float32)
        except Exception:   # a damaged cache file is recomputed
            pass
    lut = split_sum_lut()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        save_npz(path, lut=lut)
    except OSError:         # a read-only home still renders
        pass
    return lut


__all__ = ["split_sum_lut", "load_split_sum_lut", "smith_ggx_correlated", "default_cache_dir", "LUT_SIZE"]
