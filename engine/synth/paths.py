"""Camera paths of the synthetic videos (the paper's Table 1 motions), camera-to-world.

Every path lives in the scene's free zone (a disc of radius ``FREE_RADIUS`` around
``scene.free_centre`` that the furniture generator keeps empty), so centres stay ≥ 0.4 m from
every box and wall. Paths are deterministic per seed; the seed's scene fixes the zone and the
nominal camera height.

- ``line``: straight line of 2–3 m through the zone at constant speed, the camera facing along
  the motion (constant orientation).
- ``circle``: a full circle of radius 1.0–1.5 m over the sequence, the camera yawing to face the
  tangent (a circular pan).
- ``*_jitter``: plus handheld shake — a sum of sinusoids of 0.3–2.5 Hz (band-limited, smooth),
  ≈ 0.8 cm RMS per axis in position and ≈ 0.8° RMS per axis in rotation (applied in the camera
  frame: ``R = R_base · exp([ω]×)``).
- ``tumble``: a 1.5–2.5 m line while the camera turns a full 360° about its own x axis (pitching
  through the zenith and the nadir), yaws 180° and rolls ±30°: ``R = R_y(yaw) R_x(pitch) R_z(roll)``.
- ``tum:FILE``: a TUM RGB-D trajectory (optical camera frame) resampled at ``fps`` from its start
  (time-stretched when the file is shorter than the video), levelled by the one world rotation that
  turns its mean camera-up axis into +y, re-centred so its mean position is the free zone's centre
  at camera height, and shrunk uniformly only if it would leave the zone.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..geometry import Trajectory, read_tum, rotation_from_rotvec
from .scene import PATH_MAX_RADIUS, Scene, _rng, make_scene, rot_y

PATH_NAMES = ("line", "line_jitter", "circle", "circle_jitter", "tumble", "tum:FILE")
JITTER_POS_RMS = 0.008          # m, per axis
JITTER_ROT_RMS = math.radians(0.8)  # rad, per axis
TUM_MAX_VERTICAL = 0.6          # m, largest excursion from the camera height kept unscaled


def _yaw_facing(direction: np.ndarray) -> float:
    """Yaw ψ with R_y(ψ)·(0, 0, −1) = direction (horizontal)."""
    return math.atan2(-direction[0], -direction[2])


def _jitter(n: int, fps: float, rng: np.random.Generator, rms: float, k: int = 6) -> np.ndarray:
    """(n, 3) smooth band-limited noise with per-axis RMS ``rms``."""
    t = np.arange(n) / fps
    out = np.zeros((n, 3))
    for axis in range(3):
        f = rng.uniform(0.3, 2.5, k)
        ph = rng.uniform(0, 2 * np.pi, k)
        a = rng.uniform(0.3, 1.0, k) / f**0.5          # more power at low frequencies
        a *= rms / math.sqrt(np.sum(a**2) / 2)
        out[:, axis] = np.sum(a[None] * np.sin(2 * np.pi * f[None] * t[:, None] + ph[None]), axis=1)
    return out


def _progress(frames: int) -> np.ndarray:
    return np.arange(frames) / (frames - 1) if frames > 1 else np.array([0.5])


def _main_direction(scene: Scene, rng: np.random.Generator) -> np.ndarray:
    """Along the room's longer axis, turned by up to ±20°."""
    a = (0.0 if scene.room_size[0] >= scene.room_size[2] else math.pi / 2)
    a += math.radians(rng.uniform(-20, 20)) + (math.pi if rng.uniform() < 0.5 else 0.0)
    return np.array([math.cos(a), 0.0, math.sin(a)])


def make_path_info(name: str, frames: int, fps: float, seed: int,
                   scene: Scene | None = None) -> tuple[Trajectory, dict]:
    """The trajectory and a JSON-able description of how it was made."""
    if not isinstance(name, str):
        raise InputError(f"path must be a string; valid: {', '.join(PATH_NAMES)}")
    try:
        frames = int(frames)
        fps = float(fps)
    except (TypeError, ValueError):
        raise InputError("frames must be an integer and fps a number") from None
    if frames < 1:
        raise InputError(f"frames must be ≥ 1, got {frames}")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps}")
    base = name.split(":", 1)[0] if name.startswith("tum:") else name
    if base not in ("line", "line_jitter", "circle", "circle_jitter", "tumble", "tum"):
        raise InputError(f"unknown camera path {name!r}; valid: {', '.join(PATH_NAMES)}")
    if scene is None:
        scene = make_scene(seed)
    rng = _rng(seed, 4)
    jrng = _rng(seed, 5)
    h = scene.camera_height
    centre = np.array([scene.free_centre[0], h, scene.free_centre[1]])
    times = np.arange(frames) / fps
    s = _progress(frames)
    info: dict = {"name": name, "frames": frames, "fps": fps}

    if base in ("line", "line_jitter"):
        length = float(rng.uniform(2.0, 3.0))
        d = _main_direction(scene, rng)
        centres = centre + np.outer(s - 0.5, d * length)
        rots = np.repeat(rot_y(_yaw_facing(d))[None], frames, axis=0)
        info.update({"kind": "line", "length_m": length, "direction": d.tolist(),
                     "speed_m_per_s": length / max((frames - 1) / fps, 1e-12) if frames > 1 else 0.0})
    elif base in ("circle", "circle_jitter"):
        radius = float(rng.uniform(1.0, PATH_MAX_RADIUS))
        theta0 = float(rng.uniform(-np.pi, np.pi))
        sense = 1.0 if rng.uniform() < 0.5 else -1.0
        theta = theta0 + sense * 2 * np.pi * np.arange(frames) / frames
        centres = centre + radius * np.stack([np.cos(theta), np.zeros(frames), np.sin(theta)], 1)
        tang = sense * np.stack([-np.sin(theta), np.zeros(frames), np.cos(theta)], 1)
        rots = np.stack([rot_y(_yaw_facing(t)) for t in tang])
        info.update({"kind": "circle", "radius_m": radius, "theta0_rad": theta0,
                     "direction": "counter-clockwise seen from above" if sense < 0 else
                     "clockwise seen from above", "turns": 1.0})
    elif base == "tumble":
        length = float(rng.uniform(1.5, 2.5))
        d = _main_direction(scene, rng)
        centres = centre + np.outer(s - 0.5, d * length)
        yaw0 = _yaw_facing(d)
        rots = []
        for si in s:
            ry = rot_y(yaw0 + np.pi * si)
            rx = rotation_from_rotvec([2 * np.pi * si, 0.0, 0.0])
            rz = rotation_from_rotvec([0.0, 0.0, math.radians(30) * math.sin(2 * np.pi * si)])
            rots.append(ry @ rx @ rz)
        rots = np.stack(rots)
        info.update({"kind": "tumble", "length_m": length, "direction": d.tolist(),
                     "rotation": "R_y(yaw0 + π s) · R_x(2π s) · R_z(30° sin 2π s), s = k/(N−1)"})
    else:  # tum:FILE
        path = name.split(":", 1)[1]
        if not path:
            raise InputError("tum: needs a file, e.g. tum:/path/to/groundtruth.txt")
        src = read_tum(path, camera_frame="optical")
        t0 = float(src.timestamps[0])
        span = float(src.timestamps[-1] - t0)
        want = (frames - 1) / fps
        if frames == 1:
            sample = np.array([t0])
        elif span >= want:
            sample = t0 + times
        else:
            sample = t0 + np.linspace(0.0, span, frames)
        tr = src.interpolate(sample)
        up = tr.rotations[:, :, 1].mean(axis=0)
        if np.linalg.norm(up) < 1e-6:
            up = np.array([0.0, 1.0, 0.0])
        up /= np.linalg.norm(up)
        axis = np.cross(up, [0.0, 1.0, 0.0])
        ang = math.atan2(np.linalg.norm(axis), float(up[1]))
        if np.linalg.norm(axis) > 1e-12:
            r_fix = rotation_from_rotvec(axis / np.linalg.norm(axis) * ang)
        elif up[1] < 0:
            r_fix = rotation_from_rotvec([np.pi, 0.0, 0.0])
        else:
            r_fix = np.eye(3)
        rel = (tr.centres - tr.centres.mean(axis=0)) @ r_fix.T
        r_h = float(np.max(np.hypot(rel[:, 0], rel[:, 2]))) if frames else 0.0
        r_v = float(np.max(np.abs(rel[:, 1])))
        scale = min(1.0, PATH_MAX_RADIUS / max(r_h, 1e-12), TUM_MAX_VERTICAL / max(r_v, 1e-12))
        centres = centre + scale * rel
        rots = r_fix[None] @ tr.rotations
        info.update({"kind": "tum", "file": str(path), "source_start_time": t0,
                     "source_span_s": span,
                     "time_mapping": "real time from the start" if span >= want or frames == 1
                     else "stretched over the file's whole span",
                     "world_rotation": r_fix.tolist(),
                     "world_rotation_note": "R_ours = world_rotation · R_tum · diag(1,−1,−1); "
                                            "aligns the mean camera-up axis with +y",
                     "position_scale": scale,
                     "position_mapping": "c = free_centre_at_camera_height + scale · "
                                         "world_rotation · (c_tum − mean(c_tum))"})

    if base.endswith("_jitter"):
        dp = _jitter(frames, fps, jrng, JITTER_POS_RMS)
        dr = _jitter(frames, fps, jrng, JITTER_ROT_RMS)
        centres = centres + dp
        rots = rots @ rotation_from_rotvec(dr)
        info.update({"jitter_position_rms_m_per_axis": JITTER_POS_RMS,
                     "jitter_rotation_rms_deg_per_axis": math.degrees(JITTER_ROT_RMS),
                     "jitter_band_hz": [0.3, 2.5],
                     "jitter_rotation_frame": "camera (R = R_base · exp([ω]×))"})
        info["kind"] += "_jitter"
    info["camera_height_m"] = h
    return Trajectory(times, rots, centres), info


def make_path(name: str, frames: int, fps: float, seed: int) -> Trajectory:
    """Camera-to-world trajectory ``name`` (see the module doc) with ``frames`` poses at ``fps``."""
    return make_path_info(name, frames, fps, seed)[0]
