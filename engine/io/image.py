"""One reader for the images a user hands the command line (equirect frames, sun photos, masks).

``read_image``: PNG/JPEG/TIFF/WebP/… as uint8 RGB (grey, grey + alpha, RGBA and 16-bit files
converted), EXR/HDR as float32 linear RGB. Anything else is an InputError naming the file.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError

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


def read_mask(path: str | os.PathLike) -> np.ndarray:
    """(H, W) bool of a user's mask image (PNG/JPEG, any size; white = usable, black = masked)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError("cannot read mask image (expected PNG/JPEG, white = usable)", path)
    return img > 127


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


MIN_EQUIRECT_SIZE = (32, 16)   # (width, height): below this a pixel spans > 11°, no light to find
BLACK_CODE = 3                 # every pixel ≤ this: no light in the image
WHITE_CODE = 252               # every pixel ≥ this in every channel: completely overexposed
FLAT_RANGE = 2                 # every channel within this many codes: one flat colour


def write_png(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """An (H, W, 3) uint8 RGB image as a PNG at ``path``, written atomically (a reader never sees half)."""
    import cv2

    from panocomp.engine.atomic import atomic_write_bytes

    ok, data = cv2.imencode(".png", np.ascontiguousarray(np.asarray(rgb)[..., ::-1]))
    if not ok:
        raise InputError("cannot encode the PNG", path)
    path = Path(path)
    atomic_write_bytes(path, data.tobytes())
    return path


def check_equirect_size(img: np.ndarray, path=None) -> None:
    h, w = np.shape(img)[:2]
    if w < MIN_EQUIRECT_SIZE[0] or h < MIN_EQUIRECT_SIZE[1]:
        raise InputError(f"the image is {w}×{h} pixels: too small for a 360° equirect frame "
                         f"(at least {MIN_EQUIRECT_SIZE[0]}×{MIN_EQUIRECT_SIZE[1]})", path)


def check_ldr_frame(codes: np.ndarray, path=None, task: str = "work with") -> None:
    """InputError for an 8-bit equirect frame with nothing in it to ``task``: too small, all black,
    all white, or one flat colour (a blank export, a failed decode, a test card)."""
    a = np.asarray(codes)
    check_equirect_size(a, path)
    if int(a.max()) <= BLACK_CODE:
        raise InputError(f"the image is all black: there is no light to {task}", path)
    if int(a.min()) >= WHITE_CODE:
        raise InputError(f"the image is all white (completely overexposed): there is no detail to {task}",
                         path)
    flat = a.reshape(-1, a.shape[-1]) if a.ndim == 3 else a.reshape(-1, 1)
    if int((flat.max(axis=0).astype(np.int32) - flat.min(axis=0)).max()) <= FLAT_RANGE:
        raise InputError(f"the image is one flat colour (no detail at all): nothing to {task}; is it a "
                         f"blank or failed export?", path)


def equirect_aspect_warning(width: int, height: int) -> str | None:
    """A warning when an image is not 2:1, so it is unlikely to be a full 360° equirect frame."""
    if abs(width - 2 * height) <= max(2, 0.01 * width):
        return None
    return (f"the image is {width}×{height}, not 2:1: it is read as a full 360°×180° equirect frame, "
            f"so directions and solid angles will be off if it is not one")
