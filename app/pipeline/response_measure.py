"""Measuring a camera's response from a bracketed set of photos, for the CLI (``panocomp response``)
and the editor (Lighting ▸ Camera response ▸ From photos…): read the photos, their exposure times
(EXIF, or given), measure (engine.camera_response.calibrate_from_brackets) and write the table."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError


def exposure_time(path: Path) -> float | None:
    """ExposureTime (seconds) from a photo's EXIF, or None."""
    try:
        from PIL import Image

        with Image.open(path) as im:
            value = im.getexif().get_ifd(0x8769).get(33434)
        return float(value) if value else None
    except Exception:                     # any unreadable EXIF: the times must be given
        return None


def measure_response(out: Path, photos: list[Path], times: list[float] | None = None):
    """Measure from ``photos`` (exposure ``times`` in seconds, default their EXIF) and write the
    response to ``out`` (.csv / .txt); returns (the CameraResponse, the times used)."""
    from panocomp.engine.camera_response import calibrate_from_brackets, write_response_file
    from panocomp.engine.io import read_image

    out = Path(out)
    if out.suffix.lower() not in (".csv", ".txt"):
        raise InputError("the response is written as .csv or .txt (256 rows of code → light)", out)
    paths = [Path(p) for p in photos]
    images = []
    for path in paths:
        img = read_image(path)
        if img.dtype != np.uint8:
            raise InputError("an 8-bit photo (JPEG, PNG, 8-bit TIFF) is needed: the response maps 8-bit codes", path)
        images.append(img)
    if times is None:
        times = [exposure_time(p) for p in paths]
        missing = [p.name for p, t in zip(paths, times) if t is None]
        if missing:
            raise InputError(f"no exposure time in the EXIF of {', '.join(missing)}: give the times "
                             f"(seconds, in the photos' order; `panocomp response … --times`)")
    response = calibrate_from_brackets(images, list(times), paths)
    write_response_file(out, response)
    return response, list(times)


__all__ = ["measure_response", "exposure_time"]
