"""Coloured point clouds as binary little-endian PLY (x y z float64, red green blue uint8)."""
from __future__ import annotations

import os

import numpy as np

from ..atomic import atomic_path
from ..errors import InputError

_DTYPE = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"),
                   ("red", "u1"), ("green", "u1"), ("blue", "u1")])


def write_ply(path: str | os.PathLike, points: np.ndarray, colors: np.ndarray | None = None) -> None:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(points)):
        raise ValueError("write_ply: points contain NaN or inf")
    if colors is None:
        colors = np.full((len(points), 3), 200, np.uint8)
    colors = np.asarray(colors).reshape(-1, 3)
    if colors.dtype != np.uint8:
        colors = np.clip(np.round(colors), 0, 255).astype(np.uint8)
    rec = np.empty(len(points), _DTYPE)
    rec["x"], rec["y"], rec["z"] = points.T
    rec["red"], rec["green"], rec["blue"] = colors.T
    header = ("ply\nformat binary_little_endian 1.0\ncomment panocomp\n"
              f"element vertex {len(points)}\n"
              "property double x\nproperty double y\nproperty double z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    with atomic_path(path, suffix=".ply") as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header.encode("ascii"))
            fh.write(rec.tobytes())


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a PLY written by :func:`write_ply` (points (N,3) float64, colours (N,3) uint8)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise InputError(f"cannot read point cloud ({exc.strerror})", path) from None
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply") or end < 0:
        raise InputError("not a PLY file", path)
    header = data[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise InputError("only binary little-endian PLY written by panocomp is supported", path)
    count = next((int(h.split()[2]) for h in header if h.startswith("element vertex")), None)
    body = data[end + len(b"end_header\n"):]
    if count is None or len(body) < count * _DTYPE.itemsize:
        raise InputError("PLY is truncated", path)
    rec = np.frombuffer(body, _DTYPE, count)
    pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1)
    cols = np.stack([rec["red"], rec["green"], rec["blue"]], axis=1)
    return pts, cols
