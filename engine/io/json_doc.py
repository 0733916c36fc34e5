"""JSON documents the stages write: numpy values made plain, never a NaN, written atomically."""
from __future__ import annotations

import json
import os

import numpy as np

from panocomp.engine.atomic import atomic_write_text


def json_safe(obj):
    """A copy of ``obj`` that ``json.dumps(..., allow_nan=False)`` accepts: numpy arrays and scalars
    become lists and Python numbers; NaN and ±inf become null (a reader sees "unknown", not NaN)."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


def write_json(path: str | os.PathLike, doc, indent: int = 1) -> None:
    """``doc`` (made :func:`json_safe`) into ``path`` atomically, with a final newline."""
    atomic_write_text(path, json.dumps(json_safe(doc), indent=indent, allow_nan=False) + "\n")
