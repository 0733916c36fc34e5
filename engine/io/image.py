"""One reader for the images a user hands the command line (equirect frames, sun photos, masks).

``read_image``: PNG/JPEG/TIFF/WebP/… as uint8 RGB (grey, grey + alpha, RGBA and 16-bit files
converted), EXR/HDR as float32 linear RGB. Anything else is an InputError naming the file.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from engine.errors import InputError

HDR_EXTENSIONS = (".exr", ".hdr", ".pic")


def rgb_channels(img: np.ndarray) -> np.ndarray:
    """(H, W, 3) of an (H, W) or (H, W, C) RGB-ordered image: grey (+ alpha) repeated, alpha
    dropped, 16-bit codes rounded to 8 bit; other pixel types are left as they are."""
    a = np.asarray(img)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim == 3 and a.shape[2] in (1, 2):
        a = np.repeat(a[..., :1], 3, axis=2)
    a = a[..., :3]
    if a.dtype == np.uint16:
        a = np.round(a.astype(np.float32) / 257.0).astype(np.uint8)
    return a


def read_image(path: str | os.PathLike) -> np.ndarray:
    """(H, W, 3) uint8 RGB for 8/16-bit images, float32 RGB for HDR and float images."""
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", p)
    if p.suffix.lower() in HDR_EXTENSIONS:
        from .hdr_image import read_hdr_image

        return read_hdr_image(p)
    import cv2

    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise InputError("cannot read the image (expected PNG, JPEG, TIFF, EXR or HDR)", p)
    if img.ndim == 3 and img.shape[2] >= 3:
        img = img[..., 2::-1]                    # BGR(A) → RGB
    img = rgb_channels(img)
    if np.issubdtype(img.dtype, np.floating):
        img = img.astype(np.float32)
    elif img.dtype != np.uint8:
        raise InputError(f"unsupported pixel type {img.dtype} (expected 8- or 16-bit, or float)", p)
    return np.ascontiguousarray(img)
