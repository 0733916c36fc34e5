"""Linear HDR images: OpenEXR via the ``OpenEXR.File`` API, Radiance .hdr via OpenCV."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import InputError


def write_exr(path: str | os.PathLike, rgb: np.ndarray, half: bool = True) -> None:
    """Write an (H, W, 3) linear RGB image atomically; refuses NaN/inf."""
    import OpenEXR

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"write_exr expects (H, W, 3), got {rgb.shape}")
    if not np.all(np.isfinite(rgb)):
        raise ValueError("write_exr: image contains NaN or inf")
    dtype = np.float16 if half else np.float32
    data = np.ascontiguousarray(rgb.astype(dtype))
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    channels = {"RGB": data}
    with atomic_path(path, suffix=".exr") as tmp:
        with OpenEXR.File(header, channels) as f:
            f.write(str(tmp))


def read_hdr_image(path: str | os.PathLike) -> np.ndarray:
    """(H, W, 3) float32 linear RGB from .exr or .hdr/.pic; clear error for anything else."""
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", path)
    ext = path.suffix.lower()
    if ext == ".exr":
        import OpenEXR

        try:
            with OpenEXR.File(str(path)) as f:
                ch = f.channels()
                if "RGB" in ch:
                    img = np.asarray(ch["RGB"].pixels, dtype=np.float32)
                elif "RGBA" in ch:
                    img = np.asarray(ch["RGBA"].pixels, dtype=np.float32)[..., :3]
                elif all(k in ch for k in "RGB"):
                    img = np.stack([np.asarray(ch[k].pixels, np.float32) for k in "RGB"], -1)
                elif "Y" in ch:
                    y = np.asarray(ch["Y"].pixels, np.float32)
                    img = np.repeat(y[..., None], 3, axis=2)
                else:
                    raise InputError(f"EXR has no RGB or Y channels (has {sorted(ch)})", path)
        except InputError:
            raise
        except Exception as exc:  # OpenEXR raises plain exceptions for corrupt files
            raise InputError(f"cannot read EXR ({exc})", path) from None
    elif ext in (".hdr", ".pic"):
        import cv2

        bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if bgr is None or bgr.ndim != 3:
            raise InputError("cannot read Radiance HDR image", path)
        img = bgr[..., ::-1].astype(np.float32)
    else:
        raise InputError(f"not an HDR image (expected .exr or .hdr, got '{ext}')", path)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"unexpected image shape {img.shape}", path)
    img = np.ascontiguousarray(img)
    if not np.all(np.isfinite(img)):
        img = np.nan_to_num(img, nan=0.0, posinf=np.finfo(np.float32).max / 4, neginf=0.0)
    return np.maximum(img, 0.0)
