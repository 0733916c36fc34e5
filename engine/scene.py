"""The scene over time: where each object of ``project.json`` stands at a video time.

An object's transform is its own ``position``/``rotation``/``scale`` where no keyframe keys that
channel; a keyed channel follows its keyframes (position and scale lerp, rotation slerps on the
short arc) and is held before the first and after the last of them. Each channel is interpolated
between the keyframes that key it, so a keyframe may key only the rotation without pinning the
position. The model-to-world matrix is T · R · S, glTF's order.

The world is the levelled world of the light stage (``ground.json``, ``trajectory_levelled.tum``):
y up, in its units (metres when the light stage measured a scale; see app.pipeline.scene_edit).

The user-facing angles of an object (``--rotate YAW,PITCH,ROLL``) are yaw about +y (seen from
above, counter-clockwise), then pitch about +x (nose up), then roll about −z (the forward axis,
right side down): R = R_y(yaw) · R_x(pitch) · R_−z(roll).
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from .geometry import quat_canonical, slerp, trs_matrix
from .project import Keyframe, SceneObject

_CHANNELS = ("position", "rotation", "scale")
# R = R_y(yaw) · R_x(pitch) · R_z(−roll): scipy's intrinsic "YXZ" with the roll negated
_EULER_ORDER = "YXZ"


def channel_at(obj: SceneObject, channel: str, time: float) -> np.ndarray:
    """One channel (``position``, ``rotation`` x,y,z,w or ``scale``) of ``obj`` at ``time`` seconds."""
    if channel not in _CHANNELS:
        raise ValueError(f"unknown channel {channel!r}; expected one of {_CHANNELS}")
    keys: list[Keyframe] = [k for k in obj.keyframes if getattr(k, channel) is not None]
    if not keys:
        return np.asarray(getattr(obj, channel), np.float64)
    times = np.array([k.time for k in keys])
    values = np.array([getattr(k, channel) for k in keys], np.float64)
    time = float(time)
    if time <= times[0]:
        return values[0]
    if time >= times[-1]:
        return values[-1]
    i = int(np.searchsorted(times, time, side="right")) - 1
    a = (time - times[i]) / (times[i + 1] - times[i])
    if a == 0.0:
        return values[i]
    if channel == "rotation":
        return slerp(values[i], values[i + 1], a)
    return values[i] * (1.0 - a) + values[i + 1] * a


def object_transform(obj: SceneObject, time: float) -> np.ndarray:
    """(4, 4) float64 model-to-world matrix of ``obj`` at video time ``time`` (seconds)."""
    return trs_matrix(*(channel_at(obj, c, time) for c in _CHANNELS))


def asset_path(project, obj: SceneObject) -> Path:
    """The object's model file, resolved against the project folder when stored relative."""
    return Path(os.path.normpath(project.root / obj.asset))


def quat_from_yaw_pitch_roll(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Quaternion x,y,z,w (w ≥ 0) of the user-facing angles (radians; see the module docstring)."""
    from scipy.spatial.transform import Rotation      # scipy on first use: not at the editor's start-up

    return quat_canonical(Rotation.from_euler(_EULER_ORDER, [yaw, pitch, -roll]).as_quat())


def yaw_pitch_roll(rotation: Sequence[float]) -> tuple[float, float, float]:
    """The user-facing angles (radians) of a quaternion x,y,z,w; pitch in [−π/2, π/2]."""
    with warnings.catch_warnings():   # gimbal lock (pitch ±90°): scipy sets roll 0 and says so
        warnings.simplefilter("ignore", UserWarning)
        from scipy.spatial.transform import Rotation

        yaw, pitch, neg_roll = Rotation.from_quat(np.asarray(rotation, np.float64)).as_euler(_EULER_ORDER)
    return float(yaw), float(pitch), float(-neg_roll)


__all__ = ["object_transform", "channel_at", "asset_path",
           "quat_from_yaw_pitch_roll", "yaw_pitch_roll"]
