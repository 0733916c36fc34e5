"""Affine transforms as translation · rotation · scale (glTF nodes, scene objects): to a matrix and
back, vectorised, float64. Rotations are unit quaternions (x, y, z, w), docs/conventions.md."""
from __future__ import annotations

import numpy as np

from .rotations import matrix_to_quat, quat_to_matrix


def safe_quaternions(q) -> np.ndarray:
    """Normalised quaternions; a zero or non-finite one becomes the identity."""
    q = np.array(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    bad = ~np.isfinite(n) | (n < 1e-12)
    q = np.where(bad, np.array([0.0, 0.0, 0.0, 1.0]), q / np.where(bad, 1.0, n))
    return q


def trs_matrix(translation, rotation, scale) -> np.ndarray:
    """``T · R · S`` as (…, 4, 4) matrices for (…, 3), (…, 4) xyzw and (…, 3) arrays."""
    t = np.asarray(translation, dtype=np.float64)
    s = np.asarray(scale, dtype=np.float64)
    r = quat_to_matrix(safe_quaternions(rotation))
    lead = np.broadcast_shapes(t.shape[:-1], s.shape[:-1], r.shape[:-2])
    m = np.zeros(lead + (4, 4))
    m[..., :3, :3] = r * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def decompose_matrix(m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation, rotation xyzw, scale) of an affine T · R · S matrix; a negative
    determinant goes into the x scale. Shear, which TRS cannot hold, is dropped."""
    m = np.asarray(m, dtype=np.float64)
    t = m[..., :3, 3].copy()
    a = m[..., :3, :3]
    s = np.linalg.norm(a, axis=-2)
    s[..., 0] *= np.where(np.linalg.det(a) < 0, -1.0, 1.0)
    r = a / np.where(np.abs(s) < 1e-300, 1.0, s)[..., None, :]
    # the nearest rotation (polar decomposition) absorbs rounding and any shear
    u, _, vt = np.linalg.svd(r)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[..., None]
    return t, matrix_to_quat(u @ vt), s
