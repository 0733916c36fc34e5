"""Images: PNG/JPEG from a buffer view or a file beside the model, decoded to RGBA uint8.

The size is read from the PNG or JPEG header before OpenCV decodes anything, so a small file
that would decode to gigabytes is refused first.
"""
from __future__ import annotations

import struct

import cv2
import numpy as np

from .document import Document, GltfError, get_str

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def read_images(doc: Document, used: set[int]) -> list[np.ndarray]:
    """Every image decoded. One that no texture uses and that cannot be decoded (a format only an
    unsupported extension reads) becomes a 1×1 white placeholder with a warning; an unsafe URI or
    an oversized file is an error either way."""
    images = []
    for i, entry in enumerate(doc.items("images")):
        where = f"images[{i}]"
        data = _image_bytes(doc, entry, where)
        try:
            images.append(_decode(doc, where, data))
        except GltfError:
            if i in used:
                raise
            doc.warn(f"{where}: not a PNG or JPEG no texture uses; skipped")
            images.append(np.full((1, 1, 4), 255, np.uint8))
    return images


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header, None when it is neither."""
    if data[:8] == PNG_SIGNATURE and len(data) >= 24 and data[12:16] == b"IHDR":
        return struct.unpack(">II", data[16:24])
    if data[:2] == b"\xff\xd8":
        pos = 2
        while pos + 4 <= len(data):
            if data[pos] != 0xFF:
                return None
            marker = data[pos + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                pos += 2
                continue
            (length,) = struct.unpack(">H", data[pos + 2:pos + 4])
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                if pos + 9 > len(data):
                    return None
                height, width = struct.unpack(">HH", data[pos + 5:pos + 9])
                return width, height
            pos += 2 + length
    return None


def _image_bytes(doc: Document, entry: dict, where: str) -> bytes:
    if "uri" in entry:
        return doc.read_uri(get_str(doc, entry, "uri", where), where)
    view = doc.index(entry, "bufferView", "bufferViews", where, required=True)
    return bytes(doc.buffer_view(view)[0])


def _decode(doc: Document, where: str, data: bytes) -> np.ndarray:
    size = image_size(data)
    if size is None:
        doc.fail(f"{where}: not a PNG or JPEG image")
    side = doc.limits.max_image_side
    if not (0 < size[0] <= side and 0 < size[1] <= side):
        doc.fail(f"{where}: {size[0]}×{size[1]} pixels, the limit is {side}×{side}")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        doc.fail(f"{where}: the image data cannot be decoded")
    if img.dtype == np.uint16:
        img = (img.astype(np.uint32) * 255 + 32767) // 65535
    img = img.astype(np.uint8, copy=False)
    if img.ndim == 2:
        img = img[:, :, None]
    channels = img.shape[2]
    if channels == 1:
        rgba = np.concatenate([np.repeat(img, 3, axis=2), np.full_like(img, 255)], axis=2)
    elif channels == 2:          # grey + alpha
        rgba = np.concatenate([np.repeat(img[:, :, :1], 3, axis=2), img[:, :, 1:]], axis=2)
    elif channels == 3:
        rgba = cv2.cvtColor(img, cv2.COLOR_BGR2RGBA)
    else:
        rgba = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return np.ascontiguousarray(rgba)
