"""Rotations: quaternions (scalar-last x, y, z, w), rotation vectors, slerp, angular errors.

Vectorised over leading axes, float64, and safe at the edge cases solvers hit: angles near 0 and
π, non-unit or sign-flipped quaternions, antipodal bearings.
"""
from __future__ import annotations

import numpy as np


def _as64(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def quat_canonical(q) -> np.ndarray:
    """Unit quaternion with w ≥ 0 (q and −q are one rotation)."""
    q = _as64(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~np.isfinite(n)) or np.any(n < 1e-12):
        raise ValueError("quaternion is zero or not finite")
    q = q / n
    # w ≥ 0; for 180° rotations (w = 0) the first non-zero of x, y, z is made positive
    key = np.where(q[..., 3] != 0, q[..., 3],
                   np.where(q[..., 0] != 0, q[..., 0], np.where(q[..., 1] != 0, q[..., 1], q[..., 2])))
    return np.where(key[..., None] < 0, -q, q)


def quat_to_matrix(q) -> np.ndarray:
    x, y, z, w = np.moveaxis(quat_canonical(q), -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack([
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    ], axis=-1)
    return m.reshape(m.shape[:-1] + (3, 3))


def matrix_to_quat(r) -> np.ndarray:
    """Shepperd's method: picks the largest pivot, so it is stable for every angle."""
    r = _as64(r)
    lead = r.shape[:-2]
    m = r.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=1)
    k = np.argmax(diag, axis=1)
    q = np.empty((m.shape[0], 4))
    # case w largest
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2
    qw = np.stack([(m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s,
                   (m[:, 1, 0] - m[:, 0, 1]) / s, 0.25 * s], axis=1)
    s0 = np.sqrt(np.maximum(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], 1e-300)) * 2
    q0 = np.stack([0.25 * s0, (m[:, 0, 1] + m[:, 1, 0]) / s0, (m[:, 0, 2] + m[:, 2, 0]) / s0,
                   (m[:, 2, 1] - m[:, 1, 2]) / s0], axis=1)
    s1 = np.sqrt(np.maximum(1.0 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2], 1e-300)) * 2
    q1 = np.stack([(m[:, 0, 1] + m[:, 1, 0]) / s1, 0.25 * s1, (m[:, 1, 2] + m[:, 2, 1]) / s1,
                   (m[:, 0, 2] - m[:, 2, 0]) / s1], axis=1)
    s2 = np.sqrt(np.maximum(1.0 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1], 1e-300)) * 2
    q2 = np.stack([(m[:, 0, 2] + m[:, 2, 0]) / s2, (m[:, 1, 2] + m[:, 2, 1]) / s2, 0.25 * s2,
                   (m[:, 1, 0] - m[:, 0, 1]) / s2], axis=1)
    for case, val in ((3, qw), (0, q0), (1, q1), (2, q2)):
        sel = k == case
        q[sel] = val[sel]
    return quat_canonical(q).reshape(lead + (4,))


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b (the rotation b, then a), scalar-last."""
    a, b = _as64(a), _as64(b)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def rotation_from_rotvec(v) -> np.ndarray:
    """Rodrigues' formula with a Taylor series below 1e-8 rad."""
    v = _as64(v)
    theta = np.linalg.norm(v, axis=-1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    x, y, z = np.moveaxis(v, -1, 0)
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(v.shape[:-1] + (3, 3))
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def rotation_to_rotvec(r) -> np.ndarray:
    """Axis·angle in [0, π], via the quaternion (stable near 0 and π)."""
    q = matrix_to_quat(r)
    xyz = q[..., :3]
    s = np.linalg.norm(xyz, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    small = s < 1e-12
    scale = np.where(small, 2.0, angle / np.where(small, 1.0, s))
    return xyz * scale[..., None]


def rotation_angle(r) -> np.ndarray:
    """Angle of a rotation matrix in [0, π] (use on R_aᵀR_b for the angle between two)."""
    return np.linalg.norm(rotation_to_rotvec(r), axis=-1)


def slerp(q0, q1, t) -> np.ndarray:
    """Short-arc spherical interpolation; t broadcasts. Exact at t = 0, 1; stable near 0° and 180°."""
    q0, q1 = quat_canonical(q0), quat_canonical(q1)
    t = _as64(t)
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    # angle via atan2 of the difference and sum norms: accurate for nearly equal quaternions
    theta = 2.0 * np.arctan2(np.linalg.norm(q1 - q0, axis=-1, keepdims=True),
                             np.linalg.norm(q1 + q0, axis=-1, keepdims=True))
    sin_t = np.sin(theta)
    tt = t[..., None] if t.ndim else t
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    w0 = np.where(small, 1.0 - tt, np.sin((1.0 - tt) * theta) / safe)
    w1 = np.where(small, tt, np.sin(tt * theta) / safe)
    return quat_canonical(w0 * q0 + w1 * q1)


def angular_distance(a, b) -> np.ndarray:
    """Angle between two bearings (radians), accurate near 0 and π; inputs need not be unit."""
    a, b = _as64(a), _as64(b)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def chord_error(points_cam, bearings) -> np.ndarray:
    """The paper's ε_e: ‖P/‖P‖ − D‖ for points in camera coordinates and observed unit bearings."""
    p = _as64(points_cam)
    n = np.linalg.norm(p, axis=-1, keepdims=True)
    return np.linalg.norm(p / np.maximum(n, 1e-300) - _as64(bearings), axis=-1)


def tangential_error(points_cam, bearings) -> np.ndarray:
    """The paper's ε_t = 2·tan(θ/2) for the angle θ between P and D (eq. 1), ∞ when antipodal."""
    theta = angular_distance(points_cam, bearings)
    return 2.0 * np.tan(0.5 * theta)
