"""Camera-like LDR from linear HDR: one fixed exposure, Reinhard shoulder, sRGB OETF, 8 bit.

    x    = exposure · L                               (per channel, linear radiance L)
    y    = x · (1 + x / white²) / (1 + x)             (extended Reinhard; y = 1 at x = white)
    code = round(255 · srgb_oetf(clip(y, 0, 1)))

The exposure is chosen once, from the first frame, so that its median Rec.709 luminance maps to
``key`` (0.18) before the curve; every frame of a video uses the same parameters (no flicker).
The 8-bit step is one table lookup indexed by the half-float bit pattern of L (the exact formula
evaluated at each of the 65536 half values): L is rounded to 11 significant bits first, which moves
a code by at most 1 LSB, and a 1920×960 frame maps in a few tens of milliseconds.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from panocomp.engine.colour import LUMA, srgb_eotf, srgb_oetf


@dataclass(frozen=True)
class ToneCurve:
    exposure: float
    white: float = 16.0
    key: float = 0.18
    curve: str = "reinhard_extended"
    oetf: str = "srgb"

    @classmethod
    def from_frame(cls, hdr: np.ndarray, key: float = 0.18, white: float = 16.0) -> "ToneCurve":
        lum = np.asarray(hdr, np.float32)[..., :3].reshape(-1, 3) @ LUMA.astype(np.float32)
        med = float(np.median(lum))
        if not np.isfinite(med) or med <= 1e-8:
            med = max(float(np.mean(lum)), 1e-6)
        return cls(exposure=key / med, white=white, key=key)

    def curve_y(self, hdr: np.ndarray) -> np.ndarray:
        x = np.asarray(hdr, np.float32) * np.float32(self.exposure)
        w2 = np.float32(1.0 / (self.white * self.white))
        return x * (1.0 + x * w2) / (1.0 + x)

    def apply(self, hdr: np.ndarray) -> np.ndarray:
        """(H, W, 3) linear float → (H, W, 3) uint8 sRGB-encoded."""
        a = np.asarray(hdr)[..., :3]
        with np.errstate(over="ignore", invalid="ignore"):
            bits = a.astype(np.float16).view(np.uint16)
        return self._table()[bits]

    def apply_exact(self, hdr: np.ndarray) -> np.ndarray:
        """The formula without the table (float64; for checks)."""
        y = np.clip(self.curve_y(np.asarray(hdr, np.float64)[..., :3]), 0.0, 1.0)
        return np.clip(np.round(255.0 * srgb_oetf(y)), 0, 255).astype(np.uint8)

    def _table(self) -> np.ndarray:
        key = (self.exposure, self.white)
        lut = _LUT_CACHE.get(key)
        if lut is None:
            vals = np.arange(65536, dtype=np.uint32).astype(np.uint16).view(np.float16).astype(np.float64)
            vals = np.where(np.isnan(vals), 0.0, vals)
            x = np.maximum(vals, 0.0) * self.exposure
            with np.errstate(invalid="ignore", over="ignore"):
                y = x * (1.0 + x / self.white**2) / (1.0 + x)
            y = np.where(np.isinf(x), 1.0, y)
            lut = np.clip(np.round(255.0 * srgb_oetf(np.clip(y, 0.0, 1.0))), 0, 255).astype(np.uint8)
            if len(_LUT_CACHE) > 8:
                _LUT_CACHE.clear()
            _LUT_CACHE[key] = lut
        return lut

    def invert(self, ldr: np.ndarray) -> np.ndarray:
        """Linear radiance from 8-bit codes (exact inverse except for quantisation and clipping)."""
        y = srgb_eotf(np.asarray(ldr, np.float64) / 255.0)
        w2 = 1.0 / self.white**2
        # y(1 + x) = x + x² w2  →  w2 x² + (1 − y) x − y = 0
        b = 1.0 - y
        x = (-b + np.sqrt(b * b + 4 * w2 * y)) / (2 * w2)
        return (x / self.exposure).astype(np.float32)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["formula"] = ("code = round(255*srgb_oetf(clip(y,0,1))), y = x*(1+x/white^2)/(1+x), "
                        "x = exposure*L per channel")
        d["exposure_rule"] = "key / median Rec.709 luminance of frame 0, fixed for the video"
        return d


_LUT_CACHE: dict[tuple[float, float], np.ndarray] = {}
