"""Seeded variation of what SfM accuracy depends on, for benchmarks over many scenes.

``Variation.draw(seed)`` picks, from its own random stream (``default_rng([seed, 10])``, so the
room, furniture and materials streams are untouched): a texture frequency factor (every pattern
scale of every material divided by it: 0.5 = coarse blotches, 2 = fine grain), a room scale,
a furniture count, an exposure key (under/over exposure), sensor noise (Gaussian, in 8-bit
codes) and a shutter (motion blur, as a fraction of the frame interval, rendered by averaging
sub-frames along the path). ``Variation.none()`` is the plain generator.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Variation:
    texture_frequency: float = 1.0
    """Pattern frequency factor: every material's fbm/spot/poster scales divided by it."""
    room_scale: float = 1.0
    """Room extents multiplied by this (the camera's free zone stays clear)."""
    furniture: tuple[int, int] = (6, 13)
    """Range (low, high exclusive) of furniture objects."""
    exposure_key: float = 0.18
    """Median luminance of frame 0 after exposure (0.18 = the plain generator)."""
    noise_codes: float = 0.0
    """Standard deviation of Gaussian sensor noise added to the 8-bit frames."""
    shutter: float = 0.0
    """Motion blur: exposure time as a fraction of the frame interval (0 = none)."""
    blur_samples: int = 1
    """Sub-frames averaged per frame when ``shutter`` > 0."""

    @classmethod
    def none(cls) -> "Variation":
        return cls()

    @classmethod
    def draw(cls, seed: int) -> "Variation":
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 10])
        freq = float(math.exp(rng.uniform(math.log(0.5), math.log(2.5))))
        room = float(rng.uniform(0.8, 1.35))
        lo = int(rng.integers(2, 8))
        furniture = (lo, lo + int(rng.integers(2, 12)))
        key = float(math.exp(rng.uniform(math.log(0.08), math.log(0.35))))
        noise = float(rng.choice([0.0, rng.uniform(0.5, 3.0)], p=[0.3, 0.7]))
        shutter = float(rng.choice([0.0, rng.uniform(0.2, 0.6)], p=[0.4, 0.6]))
        return cls(freq, room, furniture, key, noise, shutter, 3 if shutter > 0 else 1)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["furniture"] = list(self.furniture)
        return d

    def add_noise(self, ldr: np.ndarray, frame: int, seed: int) -> np.ndarray:
        if self.noise_codes <= 0:
            return ldr
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 11, frame])
        noisy = ldr.astype(np.float32) + rng.normal(0.0, self.noise_codes, ldr.shape).astype(np.float32)
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
