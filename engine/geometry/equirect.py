"""Equirectangular pixel ↔ unit bearing, and resampling the sphere (docs/conventions.md).

Pixel coordinates are continuous with pixel centres at ``i + 0.5``. All functions broadcast over
leading axes and compute in float64.
"""
from __future__ import annotations

import numpy as np

_TWO_PI = 2.0 * np.pi


def lonlat_to_bearing(lon, lat) -> np.ndarray:
    lon = np.asarray(lon, dtype=np.float64)
    lat = np.asarray(lat, dtype=np.float64)
    lon, lat = np.broadcast_arrays(lon, lat)
    cl = np.cos(lat)
    return np.stack([cl * np.sin(lon), np.sin(lat), -cl * np.cos(lon)], axis=-1)


def bearing_to_lonlat(d) -> tuple[np.ndarray, np.ndarray]:
    """Longitude in [−π, π), latitude in [−π/2, π/2]; bearings need not be unit length."""
    d = np.asarray(d, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    horiz = np.hypot(x, z)
    lat = np.arctan2(y, horiz)
    lon = np.arctan2(x, -z)
    lon = np.where(lon >= np.pi, lon - _TWO_PI, lon)
    return lon, lat


def pixel_to_bearing(u, v, width: int, height: int) -> np.ndarray:
    lon = _TWO_PI * np.asarray(u, dtype=np.float64) / width - np.pi
    lat = 0.5 * np.pi - np.pi * np.asarray(v, dtype=np.float64) / height
    return lonlat_to_bearing(lon, lat)


def bearing_to_pixel(d, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) continuous pixel coordinates; u wrapped into [0, W)."""
    lon, lat = bearing_to_lonlat(d)
    u = (lon + np.pi) * (width / _TWO_PI)
    u = np.mod(u, width)
    u = np.where(u >= width, 0.0, u)  # mod can round up to exactly W
    v = (0.5 * np.pi - lat) * (height / np.pi)
    return u, v


def pixel_grid_bearings(width: int, height: int) -> np.ndarray:
    """Bearings of every pixel centre, shape (H, W, 3)."""
    u = np.arange(width, dtype=np.float64) + 0.5
    v = np.arange(height, dtype=np.float64) + 0.5
    return pixel_to_bearing(u[None, :], v[:, None], width, height)


def row_solid_angles(width: int, height: int) -> np.ndarray:
    """(H,) exact solid angle of one pixel of each row: 2π/W · (sin φ_top − sin φ_bottom), so a
    map's pixels sum to exactly 4π. Integrals over the sphere weight by it, never by cos φ."""
    edges = 0.5 * np.pi - np.pi * np.arange(height + 1, dtype=np.float64) / height
    return (2.0 * np.pi / width) * (np.sin(edges[:-1]) - np.sin(edges[1:]))


def _pad_sphere(img: np.ndarray) -> np.ndarray:
    """Pad one pixel on each side so bilinear lookups wrap at the seam and cross the poles.

    Across a pole the neighbour of column λ is column λ + π of the same row.
    """
    w = img.shape[1]
    half = w // 2
    top = np.roll(img[:1], half, axis=1)
    bottom = np.roll(img[-1:], half, axis=1)
    tall = np.concatenate([top, img, bottom], axis=0)
    return np.concatenate([tall[:, -1:], tall, tall[:, :1]], axis=1)


def sample_equirect(img: np.ndarray, bearings: np.ndarray) -> np.ndarray:
    """Bilinear lookup of an equirect image at world bearings (any leading shape).

    Returns the image's dtype for uint8 input (rounded), float32 otherwise.
    """
    import cv2

    img = np.asarray(img)
    if img.ndim not in (2, 3):
        raise ValueError(f"expected an (H, W[, C]) image, got shape {img.shape}")
    h, w = img.shape[:2]
    bearings = np.asarray(bearings, dtype=np.float64)
    lead = bearings.shape[:-1]
    flat = bearings.reshape(-1, 3)
    u, v = bearing_to_pixel(flat, w, h)
    # padded image: column 0 is the wrap of column W-1, row 0 the row across the pole
    map_x = (u + 0.5).astype(np.float32)
    map_y = (v + 0.5).astype(np.float32)
    src = img if img.dtype == np.uint8 else img.astype(np.float32, copy=False)
    padded = _pad_sphere(src)
    n = map_x.shape[0]
    if n == 0:
        return np.zeros(lead + img.shape[2:], dtype=src.dtype)
    # cv2.remap wants 2-D maps of at most SHRT_MAX per side: fold the list into rows
    cols = min(n, 8192)
    rows = -(-n // cols)
    mx = np.zeros(rows * cols, np.float32)
    my = np.zeros(rows * cols, np.float32)
    mx[:n], my[:n] = map_x, map_y
    out = cv2.remap(padded, mx.reshape(rows, cols), my.reshape(rows, cols),
                    interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out = out.reshape((rows * cols,) + img.shape[2:])[:n]
    return out.reshape(lead + img.shape[2:])


def rotate_equirect(img: np.ndarray, rotation: np.ndarray, out_size: tuple[int, int] | None = None) -> np.ndarray:
    """Resample the sphere: the output pixel with bearing d samples the input at bearing R·d.

    ``out_size`` is (width, height), default the input's. The world-aligned view of a frame with
    camera-to-world ``R_wc`` is ``rotate_equirect(frame, R_wc.T)``; what that camera sees of a
    world-aligned map is ``rotate_equirect(world_map, R_wc)`` (docs/conventions.md).
    """
    h, w = np.asarray(img).shape[:2]
    ow, oh = out_size if out_size is not None else (w, h)
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError("rotation must be a finite 3×3 matrix")
    dirs = pixel_grid_bearings(ow, oh) @ r.T
    return sample_equirect(img, dirs)
