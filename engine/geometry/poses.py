"""Camera-to-world trajectories and the TUM text format (docs/conventions.md, "Poses")."""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .rotations import matrix_to_quat, quat_to_matrix, slerp

# R_ours = R_optical · diag(1, −1, −1): optical cameras look along +z with y down.
OPTICAL_TO_OURS = np.diag([1.0, -1.0, -1.0])


@dataclass
class Trajectory:
    """``N`` camera-to-world poses: ``rotations`` (N,3,3) R_wc, ``centres`` (N,3), ``timestamps`` (N,)."""

    timestamps: np.ndarray
    rotations: np.ndarray
    centres: np.ndarray

    def __post_init__(self):
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64).reshape(-1)
        self.rotations = np.asarray(self.rotations, dtype=np.float64).reshape(-1, 3, 3)
        self.centres = np.asarray(self.centres, dtype=np.float64).reshape(-1, 3)
        n = len(self.timestamps)
        if len(self.rotations) != n or len(self.centres) != n:
            raise ValueError("timestamps, rotations and centres differ in length")
        for name in ("timestamps", "rotations", "centres"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"trajectory {name} contain NaN or inf")

    def __len__(self) -> int:
        return len(self.timestamps)

    @classmethod
    def from_quaternions(cls, timestamps, quats_xyzw, centres) -> "Trajectory":
        return cls(timestamps, quat_to_matrix(quats_xyzw), centres)

    @property
    def quaternions(self) -> np.ndarray:
        return matrix_to_quat(self.rotations)

    def world_to_camera(self, points_world: np.ndarray, index: int) -> np.ndarray:
        """Points (…,3) in the camera frame of pose ``index``."""
        return (np.asarray(points_world, np.float64) - self.centres[index]) @ self.rotations[index]

    def camera_to_world(self, points_cam: np.ndarray, index: int) -> np.ndarray:
        return np.asarray(points_cam, np.float64) @ self.rotations[index].T + self.centres[index]

    def path_length(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.centres, axis=0), axis=1)))

    def interpolate(self, times) -> "Trajectory":
        """Poses at ``times`` (seconds): slerp rotations, lerp centres, clamped at the ends."""
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        ts = self.timestamps
        if len(ts) == 1:
            return Trajectory(times, np.repeat(self.rotations, len(times), 0),
                              np.repeat(self.centres, len(times), 0))
        idx = np.clip(np.searchsorted(ts, times, side="right") - 1, 0, len(ts) - 2)
        span = ts[idx + 1] - ts[idx]
        a = np.clip((times - ts[idx]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
        q = self.quaternions
        rot = quat_to_matrix(slerp(q[idx], q[idx + 1], a))
        cen = self.centres[idx] * (1 - a)[:, None] + self.centres[idx + 1] * a[:, None]
        return Trajectory(times, rot, cen)


def write_tum(path: str | os.PathLike, traj: Trajectory, header: str | None = None) -> None:
    """Write ``timestamp tx ty tz qx qy qz qw`` lines atomically."""
    from ..atomic import atomic_write_text

    q = traj.quaternions
    lines = [] if header is None else [f"# {line}" for line in header.splitlines()]
    lines.append("# timestamp tx ty tz qx qy qz qw (camera-to-world, panocomp conventions)")
    for t, c, qq in zip(traj.timestamps, traj.centres, q):
        lines.append(f"{t:.9f} {c[0]:.9f} {c[1]:.9f} {c[2]:.9f} "
                     f"{qq[0]:.12f} {qq[1]:.12f} {qq[2]:.12f} {qq[3]:.12f}")
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_tum(path: str | os.PathLike, camera_frame: str = "ours") -> Trajectory:
    """Read a TUM trajectory; ``camera_frame="optical"`` converts an x-right/y-down/z-forward camera."""
    if camera_frame not in ("ours", "optical"):
        raise ValueError("camera_frame must be 'ours' or 'optical'")
    try:
        with open(path, encoding="utf-8") as fh:
            raw = fh.read()
    except OSError as exc:
        raise InputError(f"cannot read trajectory ({exc.strerror})", path) from None
    rows = []
    for lineno, line in enumerate(raw.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise InputError(f"line {lineno} is not numeric: {line[:60]!r}", path) from None
        if len(values) != 8 or not np.all(np.isfinite(values)):
            raise InputError(f"line {lineno} needs 8 finite numbers (t tx ty tz qx qy qz qw)", path)
        rows.append(values)
    if not rows:
        raise InputError("no poses in trajectory file", path)
    a = np.array(rows)
    if np.any(np.linalg.norm(a[:, 4:8], axis=1) < 1e-9):
        raise InputError("a pose has a zero quaternion", path)
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    rot = quat_to_matrix(a[:, 4:8])
    if camera_frame == "optical":
        rot = rot @ OPTICAL_TO_OURS
    return Trajectory(a[:, 0], rot, a[:, 1:4])
