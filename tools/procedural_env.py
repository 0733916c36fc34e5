"""Procedural HDR environment maps for training the inverse tone mapper (tools/train_itm.py).

Ten real maps teach a model ten lighting situations; these add variety in what decides shadows —
how strong the sun or the lamps are against everything else — with physically plausible ratios:

- outdoor: a sky gradient with a circumsolar glow, a sun disc whose irradiance is 0.3–10× the
  sky's (haze, thin cloud), noise clouds that can cover the sun, a lit textured ground, and a
  horizon of hills or buildings that can hide it;
- indoor: textured walls, floor and ceiling, 0–3 windows 5–200× brighter than the walls (some
  showing a sky), 0–4 lamps or ceiling panels 50–10⁴× brighter, and the glow they cast.

Radiance is linear, in arbitrary units (the sample builder sets the exposure). Every random
choice comes from the ``numpy.random.Generator`` passed in. Training-time code: the product never
imports it.
"""
from __future__ import annotations

import math

import numpy as np

from panocomp.engine.geometry import pixel_grid_bearings

SUN_RADIUS_DEG = 0.27


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def _direction(azimuth: float, elevation: float) -> np.ndarray:
    """World direction (docs/conventions.md: y up, azimuth 0 = −z) of an azimuth/elevation in radians."""
    ce = math.cos(elevation)
    return np.array([ce * math.sin(azimuth), math.sin(elevation), -ce * math.cos(azimuth)])


def _noise(d: np.ndarray, rng, octaves: int = 24, scale: tuple[float, float] = (1.0, 12.0)) -> np.ndarray:
    """Band-limited noise on the sphere in about [−1, 1]: sum of random plane waves of the bearings."""
    out = np.zeros(d.shape[:-1])
    for _ in range(octaves):
        k = _unit(rng.normal(size=3)) * rng.uniform(*scale) * 2 * math.pi
        out += np.cos(d @ k + rng.uniform(0, 2 * math.pi)) / max(np.linalg.norm(k), 1.0) ** 0.5
    return out / (np.std(out) * 2.5 + 1e-9)


def _colour(rng, base, spread=0.15) -> np.ndarray:
    return np.clip(np.asarray(base, np.float64) * np.exp(rng.normal(0, spread, 3)), 1e-4, None)


def _add_disc(img, d, centre, radius_rad, irradiance_rgb, pixel_sr):
    """A uniform disc carrying ``irradiance_rgb`` (radiance × solid angle), at least one pixel wide."""
    cos_t = np.clip(d @ centre, -1.0, 1.0)
    r = max(radius_rad, math.sqrt(pixel_sr.max() / math.pi) * 0.75)
    inside = cos_t >= math.cos(r)
    if not inside.any():   # narrower than the pixel grid resolves: the nearest pixel
        inside = cos_t == cos_t.max()
    omega = float(pixel_sr[inside].sum())
    img[inside] += np.asarray(irradiance_rgb) / omega


def outdoor(rng, width: int = 1024) -> np.ndarray:
    return outdoor_with_sun(rng, width)[0]


def outdoor_with_sun(rng, width: int = 1024, aureole: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(HDR map, sun direction). ``aureole`` > 0 adds the circumsolar aureole of a hazy sky,
    ``aureole`` × (0.5° / γ)² times the sky at angle γ from the sun: under auto exposure it blows
    out into the glare, tens of degrees wide, in which the key light must find the sun."""
    h = width // 2
    d = pixel_grid_bearings(width, h)
    el = np.arcsin(np.clip(d[..., 1], -1, 1))
    pixel_sr = (2 * math.pi / width) * (math.pi / h) * np.cos(el)
    sun = _direction(rng.uniform(-math.pi, math.pi), math.radians(rng.uniform(2.0, 75.0)))
    zenith = _colour(rng, [0.25, 0.45, 1.0], 0.2)
    horizon = _colour(rng, [0.9, 0.95, 1.0], 0.15)
    if sun[1] < 0.2:                        # low sun: warmer horizon, stronger glow
        horizon = horizon * np.array([1.3, 1.0, 0.7])
    t = np.clip(d[..., 1], 0, 1)[..., None] ** rng.uniform(0.3, 0.8)
    sky = horizon * (1 - t) + zenith * t
    gamma = np.arccos(np.clip(d @ sun, -1, 1))
    glow_width = math.radians(rng.uniform(3.0, 20.0))
    sky = sky * (1 + rng.uniform(0.5, 6.0) * np.exp(-gamma / glow_width))[..., None]
    if aureole > 0:
        g0 = math.radians(0.5)
        sky = sky * (1 + aureole * (g0 / np.maximum(gamma, g0)) ** 2)[..., None]
    # clouds: noise above a threshold, lit on the sun side
    cover = rng.uniform(0.0, 0.8)
    n = _noise(d, rng)
    cloud = np.clip((n - (1 - 2 * cover)) * 3.0, 0, 1) * (d[..., 1] > 0)
    cloud_col = _colour(rng, [1.0, 1.0, 1.0], 0.1) * rng.uniform(0.8, 3.0)
    sky = sky * (1 - cloud[..., None]) + cloud[..., None] * cloud_col * (
        0.6 + 0.4 * np.clip(d @ sun, 0, 1))[..., None]
    img = np.where((d[..., 1] > 0)[..., None], sky, 0.0)
    up = d[..., 1] > 0
    e_sky = float(np.sum((img @ np.array([0.2126, 0.7152, 0.0722]))[up] * d[..., 1][up]
                         * pixel_sr[up]))
    # the sun: irradiance (at normal incidence) a multiple of the sky's, dimmed by a cloud over it
    ratio = math.exp(rng.uniform(math.log(0.3), math.log(10.0)))
    sun_px = np.unravel_index(np.argmax(d @ sun), gamma.shape)
    dim = 1.0 - 0.97 * float(cloud[sun_px])
    sun_rgb = _colour(rng, [1.0, 0.97, 0.92], 0.05) * (1.0 if sun[1] > 0.2 else np.array([1.0, 0.8, 0.55]))
    e_sun = ratio * e_sky * dim / max(float(sun[1]), 0.05)
    _add_disc(img, d, sun, math.radians(SUN_RADIUS_DEG), sun_rgb * e_sun, pixel_sr)
    # ground: albedo × irradiance / π, textured
    albedo = _colour(rng, [0.25, 0.22, 0.18], 0.3) * rng.uniform(0.3, 1.5)
    tex = np.exp(0.4 * _noise(d, rng, scale=(4.0, 40.0)))[..., None]
    e_ground = e_sky + e_sun * max(float(sun[1]), 0.0)
    ground = albedo * tex * e_ground / math.pi
    img = np.where((d[..., 1] <= 0)[..., None], ground, img)
    # a horizon of hills or buildings in front of the sky
    az = np.arctan2(d[..., 0], -d[..., 2])
    prof = np.zeros(width)
    lon = (np.arange(width) + 0.5) / width * 2 * math.pi - math.pi
    if rng.random() < 0.5:     # hills: smooth profile
        for _ in range(6):
            prof += rng.uniform(0, 4) * np.cos(rng.integers(1, 8) * lon + rng.uniform(0, 2 * math.pi))
        prof = np.radians(np.clip(prof + rng.uniform(0, 8), 0, 30))
    else:                      # buildings: blocks
        edges = np.sort(rng.uniform(-math.pi, math.pi, rng.integers(4, 14)))
        heights = np.radians(rng.uniform(0, 35, len(edges)) * (rng.random(len(edges)) < 0.7))
        prof = heights[np.searchsorted(edges, lon) % len(edges)]
    col = np.clip(((az + math.pi) / (2 * math.pi) * width).astype(int), 0, width - 1)
    behind = (el > 0) & (el < prof[col])
    occ = _colour(rng, [0.3, 0.3, 0.28], 0.3) * rng.uniform(0.2, 1.0) * tex * (e_sky / math.pi)
    sun_az = math.atan2(sun[0], -sun[2])
    lit = 1 + 0.3 * (e_sun / max(e_sky, 1e-9)) * np.clip(np.cos(az - sun_az), 0, 1)[..., None]  # sunlit faces
    img = np.where(behind[..., None], occ * lit, img)
    return img.astype(np.float32), sun


def indoor(rng, width: int = 1024) -> np.ndarray:
    h = width // 2
    d = pixel_grid_bearings(width, h)
    el = np.arcsin(np.clip(d[..., 1], -1, 1))
    az = np.arctan2(d[..., 0], -d[..., 2])
    pixel_sr = (2 * math.pi / width) * (math.pi / h) * np.cos(el)
    wall = _colour(rng, [0.8, 0.75, 0.7], 0.25)
    tex = np.exp(0.3 * _noise(d, rng, scale=(3.0, 30.0)))[..., None]
    img = wall * tex * np.where(d[..., 1] > 0.6, rng.uniform(0.6, 1.4), 1.0)[..., None]
    img = np.where((d[..., 1] < -0.5)[..., None], img * _colour(rng, [0.6, 0.5, 0.4], 0.3), img)
    glow = np.zeros(d.shape[:-1])
    for _ in range(int(rng.integers(0, 4))):       # windows: rectangles in azimuth/elevation
        a0, e0 = rng.uniform(-math.pi, math.pi), math.radians(rng.uniform(-10, 40))
        wa, we = math.radians(rng.uniform(8, 50)), math.radians(rng.uniform(10, 40))
        da = np.angle(np.exp(1j * (az - a0)))
        inside = (np.abs(da) < wa / 2) & (np.abs(el - e0) < we / 2)
        bright = math.exp(rng.uniform(math.log(5), math.log(200)))
        view = _colour(rng, [0.7, 0.85, 1.0], 0.2) * (1 + 0.5 * np.clip(d[..., 1:2], 0, 1))
        img = np.where(inside[..., None], bright * view, img)
        centre = _direction(a0, e0)
        glow += bright * 0.02 * np.exp(-np.arccos(np.clip(d @ centre, -1, 1)) / math.radians(25))
    for _ in range(int(rng.integers(0, 5))):       # lamps and ceiling panels
        centre = _direction(rng.uniform(-math.pi, math.pi), math.radians(rng.uniform(15, 88)))
        radius = math.radians(rng.uniform(0.5, 4.0))
        ratio = math.exp(rng.uniform(math.log(50), math.log(1e4)))
        e_lamp = ratio * float(wall.mean()) * math.pi * radius ** 2
        _add_disc(img, d, centre, radius, _colour(rng, [1.0, 0.9, 0.75], 0.1) * e_lamp, pixel_sr)
        glow += ratio * radius ** 2 * 3.0 * np.exp(-np.arccos(np.clip(d @ centre, -1, 1)) / math.radians(30))
    img = img + wall * glow[..., None] * tex
    return img.astype(np.float32)


def procedural_map(rng, width: int = 1024) -> tuple[str, np.ndarray]:
    """(kind, HDR map (width/2, width, 3) float32): outdoor 60 %, indoor 40 %."""
    if rng.random() < 0.6:
        return "outdoor", outdoor(rng, width)
    return "indoor", indoor(rng, width)
