"""GGX-prefiltered specular mip chain of an equirect HDR map (the split-sum "prefiltered radiance").

Level ``k`` of ``n`` holds, for roughness ``r_k = k / (n − 1)`` (GGX ``α = r²``), the radiance
convolved with the GGX lobe under the usual ``N = V = R`` assumption (Karis 2013):

    P(N) = Σ_L L(L) · D(N·H) · max(0, N·L) · dω_L  /  Σ_L D(N·H) · max(0, N·L) · dω_L,
    H = normalize(N + L),   D(h) = α² / (π ((h)²(α² − 1) + 1)²),   (N·H)² = (1 + N·L) / 2

which is the deterministic (brute-force) version of Karis's importance-sampled estimator
(pdf(L) = D·(N·H)/(4 V·H) = D/4 when V = N, sample weight N·L). Level 0 is the map itself
(roughness 0: a mirror), level k is ``base_width / 2^k`` wide.

Brute force, but fast: the weight depends only on the two latitudes and the longitude difference,
so each output row is a sum over source rows of circular correlations along longitude, done with
one FFT per source row (cost O(H_out · H_src · W log W) instead of O(pixels²)). A 256×128 base
takes well under a second. Maps are linear float32 (…, 3), bearings per docs/conventions.md.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from panocomp.engine.geometry import row_solid_angles
from panocomp.engine.io import load_npz, save_npz


DEFAULT_LEVELS = 6
DEFAULT_BASE_WIDTH = 256
MIN_WIDTH = 8


@dataclass
class GGXChain:
    """Prefiltered mips: ``mips[k]`` is (H_k, W_k, 3) float32 for ``roughness[k]``."""

    mips: list[np.ndarray]
    roughness: np.ndarray

    def level_for(self, roughness: float) -> float:
        """Fractional mip level of a roughness (linear in roughness, as the chain is built)."""
        r = float(np.clip(roughness, 0.0, 1.0))
        return float(np.interp(r, self.roughness, np.arange(len(self.roughness))))

    def save(self, path: str | os.PathLike) -> None:
        arrays = {f"mip_{k}": m.astype(np.float32) for k, m in enumerate(self.mips)}
        save_npz(path, roughness=np.asarray(self.roughness, np.float64), **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GGXChain":
        z = load_npz(path)
        rough = z["roughness"]
        return cls([z[f"mip_{k}"] for k in range(len(rough))], rough)


def resize_to_2to1(img: np.ndarray, width: int) -> np.ndarray:
    """``img`` as a float32 2:1 map ``width`` columns wide: area-averaged down (energy kept),
    bilinear up."""
    import cv2

    h, w = img.shape[:2]
    height = max(1, width // 2)
    if (w, h) == (width, height):
        return np.ascontiguousarray(img, dtype=np.float32)
    interp = cv2.INTER_AREA if width < w else cv2.INTER_LINEAR
    return cv2.resize(np.ascontiguousarray(img, dtype=np.float32), (width, height), interpolation=interp)


def ggx_d(cos_nh2, alpha: float) -> np.ndarray:
    """GGX/Trowbridge-Reitz normal distribution D from (N·H)²."""
    a2 = alpha * alpha
    t = cos_nh2 * (a2 - 1.0) + 1.0
    return a2 / (np.pi * t * t)


def prefilter_level(src: np.ndarray, roughness: float) -> np.ndarray:
    """One GGX-convolved map at the source's resolution (linear RGB, float32)."""
    src = np.asarray(src, np.float64)
    h, w = src.shape[:2]
    if roughness <= 0.0:
        return src.astype(np.float32)
    alpha = max(float(roughness) ** 2, 1e-4)
    lat = 0.5 * np.pi - np.pi * (np.arange(h) + 0.5) / h
    dlon = 2.0 * np.pi * np.arange(w) / w                          # source col − output col
    sl, cl = np.sin(lat), np.cos(lat)
    # cos(N, L) for output row i, source row j, longitude offset k: (H, H, W)
    c = (cl[:, None, None] * cl[None, :, None]) * np.cos(dlon)[None, None, :] \
        + (sl[:, None, None] * sl[None, :, None])
    wgt = ggx_d(0.5 * (1.0 + c), alpha) * np.maximum(c, 0.0) * row_solid_angles(w, h)[None, :, None]
    norm = wgt.sum(axis=(1, 2))                                    # (H,)
    # out[i, m] = Σ_j Σ_k wgt[i, j, k] · src[j, (m + k) mod W]: circular correlation along longitude
    wf = np.fft.rfft(wgt, axis=2)                                  # (H, H, F)
    sf = np.fft.rfft(src, axis=1)                                  # (H, F, 3)
    of = np.einsum("ijf,jfc->ifc", np.conj(wf), sf)
    out = np.fft.irfft(of, n=w, axis=1) / norm[:, None, None]
    return np.maximum(out, 0.0).astype(np.float32)


def prefilter_ggx(env, levels: int = DEFAULT_LEVELS, base_width: int = DEFAULT_BASE_WIDTH) -> GGXChain:
    """The chain: level k is ``max(base_width >> k, 8)`` wide, roughness k/(levels−1).

    Each rough level is convolved at twice its output width (from the area-averaged base, which
    conserves energy, e.g. of a sun smaller than a pixel) and then area-averaged by 2.
    """
    a = np.asarray(env)
    if a.ndim != 3 or a.shape[2] < 3:
        raise ValueError(f"expected an (H, W, 3) equirect map, got {a.shape}")
    a = a[..., :3].astype(np.float32)
    if not np.all(np.isfinite(a)):
        raise ValueError("environment map contains NaN or inf")
    if levels < 1:
        raise ValueError("levels must be ≥ 1")
    base_width = int(base_width) - int(base_width) % 2
    if base_width < MIN_WIDTH:
        raise ValueError(f"base_width must be ≥ {MIN_WIDTH}")
    base = resize_to_2to1(a, base_width)
    rough = np.linspace(0.0, 1.0, levels) if levels > 1 else np.zeros(1)
    mips = []
    for k, r in enumerate(rough):
        width = max(base_width >> k, MIN_WIDTH)
        if k == 0 or r <= 0.0:
            mips.append(resize_to_2to1(base, width))
            continue
        work = min(base_width, 2 * width)
        level = prefilter_level(resize_to_2to1(base, work), float(r))
        mips.append(resize_to_2to1(level, width))
    return GGXChain(mips, rough)


__all__ = ["GGXChain", "prefilter_ggx", "prefilter_level", "ggx_d", "resize_to_2to1", "DEFAULT_LEVELS",
           "DEFAULT_BASE_WIDTH"]
