"""NPZ without pickle: object arrays are refused on save and on load."""
from __future__ import annotations

import os

import numpy as np

from ..atomic import atomic_path
from ..errors import InputError


def save_npz(path: str | os.PathLike, **arrays) -> None:
    for name, a in arrays.items():
        if np.asarray(a).dtype == object:
            raise TypeError(f"save_npz: array {name!r} has dtype object (would need pickle)")
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)


def load_npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read NPZ ({exc})", path) from None
