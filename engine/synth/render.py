"""``render_synthetic``: a ground-truth 360° video of a synthetic room, with everything it took.

Output folder::

    video.mp4            LDR equirect H.264 with 360° metadata (fixed exposure, see tone.py)
    groundtruth.tum      camera-to-world pose per frame, timestamp = frame / fps
    points.ply           ground-truth 3-D points (box corners + surface samples), albedo colours
    env/frame_%06d.exr   per-frame linear HDR render at env_width (float32 EXR; camera frame)
    scene.json           seed, path, sizes, room/boxes/window, light, tone curve, camera height

The render goes into a hidden temp folder next to ``out_dir`` that is renamed into place at the
end; a cancel or an error removes it and leaves ``out_dir`` as it was.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_text
from ..errors import InputError
from ..geometry import Trajectory, write_tum
from ..io import write_exr, write_ply
from ..progress import Progress, report
from .paths import make_path_info
from .points import point_colours, sample_surface_points
from .renderer import SynthRenderer, sun_prefilter
from .scene import make_scene
from .tone import ToneCurve

SCHEMA_VERSION = 1
N_POINTS = 6000


@dataclass
class SynthResult:
    out_dir: Path
    video: Path
    trajectory: Trajectory
    points: int
    scene: dict


def _check_int(name: str, value, lo: int, even: bool = False) -> int:
    try:
        iv = int(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an integer, got {value!r}") from None
    if iv != value or iv < lo or (even and iv % 2):
        raise InputError(f"{name} must be {'an even' if even else 'an'} integer ≥ {lo}, got {value!r}")
    return iv


def area_downsample(img: np.ndarray, width: int) -> np.ndarray:
    """(H, W, C) → (width/2, width, C) by area averaging (exact block means when W divides)."""
    h, w = img.shape[:2]
    oh = width // 2
    if w == width and h == oh:
        return np.ascontiguousarray(img)
    if w % width == 0 and h % oh == 0:
        fx, fy = w // width, h // oh
        return img.reshape(oh, fy, width, fx, -1).mean(axis=(1, 3), dtype=np.float64).astype(np.float32)
    import cv2

    return cv2.resize(np.ascontiguousarray(img, dtype=np.float32), (width, oh), interpolation=cv2.INTER_AREA)


def _prepare_out_dir(out_dir: Path) -> None:
    if out_dir.exists():
        if not out_dir.is_dir():
            raise InputError("output exists and is not a folder", out_dir)
        if any(out_dir.iterdir()) and not (out_dir / "scene.json").is_file():
            raise InputError("output folder is not empty and holds no earlier synthetic render; "
                             "choose an empty or new folder", out_dir)


def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    return 0o022


def _commit(tmp: Path, out_dir: Path) -> None:
    """Move the finished temp folder into place (replacing an earlier render)."""
    mask = _umask()
    for folder, _, files in os.walk(tmp):       # temp files are private (0600); results are not
        os.chmod(folder, 0o777 & ~mask)
        for name in files:
            os.chmod(os.path.join(folder, name), 0o666 & ~mask)
    old = None
    if out_dir.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old-", dir=out_dir.parent))
        old.rmdir()
        os.replace(out_dir, old)
    os.replace(tmp, out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _sub_frame_poses(traj: Trajectory, k: int, variation) -> list[tuple[np.ndarray, np.ndarray]]:
    """Poses of the sub-frames averaged for motion blur (centred on frame k), or frame k alone."""
    if variation is None or variation.shutter <= 0 or variation.blur_samples < 2 or len(traj) < 2:
        return [(traj.rotations[k], traj.centres[k])]
    from ..geometry import matrix_to_quat, quat_to_matrix, slerp

    n = len(traj)
    out = []
    for off in variation.shutter * (np.linspace(0.0, 1.0, variation.blur_samples) - 0.5):
        a, b = (k, k + 1) if (off >= 0 and k + 1 < n) or k == 0 else (k - 1, k)
        x = (k + off - a) / (b - a)
        q = slerp(matrix_to_quat(traj.rotations[a][None]), matrix_to_quat(traj.rotations[b][None]),
                  np.array([x]))
        out.append((quat_to_matrix(q)[0], (1 - x) * traj.centres[a] + x * traj.centres[b]))
    return out


def render_synthetic(out_dir, path: str = "circle", frames: int = 60, width: int = 960, seed: int = 0,
                     fps: float = 30.0, light: str = "sun", samples: int = 2, env_width: int = 256,
                     crf: int = 16, progress: Progress | None = None, variation=None) -> SynthResult:
    """Render a ground-truth synthetic 360° video into ``out_dir`` (see the module doc).

    ``variation``: a :class:`engine.synth.variation.Variation` (``Variation.draw(seed)`` for a
    benchmark scene: texture frequency, room size, furniture, exposure, noise, motion blur), or
    None for the plain generator."""
    from ..video import VideoWriter

    width = _check_int("width", width, 64, even=True)
    height = width // 2
    env_width = _check_int("env_width", env_width, 16, even=True)
    samples = _check_int("samples", samples, 1)
    if samples > 8:
        raise InputError(f"samples must be 1..8, got {samples}")
    frames = _check_int("frames", frames, 1)
    seed = _check_int("seed", seed, -(2**31))
    crf = _check_int("crf", crf, 0)
    if light not in ("sun", "lamp"):
        raise InputError(f"unknown light {light!r}; valid: sun, lamp")
    out_dir = Path(out_dir)
    scene = make_scene(seed, light, variation)
    traj, path_info = make_path_info(path, frames, fps, seed, scene)
    fps = float(fps)
    _prepare_out_dir(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.synth-", dir=out_dir.parent))
    renderer = env_renderer = None
    try:
        (tmp / "env").mkdir()
        renderer = SynthRenderer(scene, width, samples)
        if env_width > width:
            env_renderer = SynthRenderer(scene, env_width, samples, ctx=renderer.ctx, ambient=renderer.ambient)
        tone = None
        with VideoWriter(tmp / "video.mp4", width, height, fps, crf=crf, preset="medium",
                         spherical=True, stereo="mono") as vw:
            for k in range(frames):
                report(progress, k, frames, f"frame {k + 1}/{frames}")
                R, c = traj.rotations[k], traj.centres[k]
                subs = _sub_frame_poses(traj, k, variation)
                if len(subs) > 1:   # motion blur: the mean radiance over the shutter
                    hdr = sum(renderer.render(r_s, c_s)[..., :3] for r_s, c_s in subs) / len(subs)
                else:
                    hdr = renderer.render(R, c)[..., :3]
                if tone is None:
                    tone = ToneCurve.from_frame(hdr) if variation is None else \
                        ToneCurve.from_frame(hdr, key=variation.exposure_key)
                ldr = tone.apply(hdr)
                vw.write(ldr if variation is None else variation.add_noise(ldr, k, seed))
                env = env_renderer.render(R, c)[..., :3] if env_renderer else area_downsample(hdr, env_width)
                if not np.all(np.isfinite(env)):
                    raise RuntimeError(f"frame {k}: the HDR render contains NaN or inf")
                write_exr(tmp / "env" / f"frame_{k:06d}.exr", env, half=False)
        report(progress, frames, frames, "ground-truth points")
        pts, sids, axes = sample_surface_points(scene, N_POINTS)
        cols = point_colours(renderer, pts, sids, axes)
        write_ply(tmp / "points.ply", pts, cols)
        write_tum(tmp / "groundtruth.tum", traj,
                  header=f"panocomp synthetic ground truth: seed {seed}, path {path}, {fps:g} fps")
        doc = _scene_json(scene, seed=seed, path=path, path_info=path_info, frames=frames, fps=fps,
                          width=width, height=height, samples=samples, env_width=env_width,
                          crf=crf, tone=tone, n_points=len(pts), indirect=renderer.ambient)
        if variation is not None:
            doc["variation"] = variation.to_dict()
        atomic_write_text(tmp / "scene.json", json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
        for r in (env_renderer, renderer):
            if r is not None:
                r.release()
        renderer = env_renderer = None
        _commit(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        for r in (env_renderer, renderer):
            if r is not None:
                r.release()
    return SynthResult(out_dir=out_dir, video=out_dir / "video.mp4", trajectory=traj,
                       points=int(len(pts)), scene=doc)


def _scene_json(scene, *, seed, path, path_info, frames, fps, width, height, samples, env_width,
                crf, tone: ToneCurve, n_points, indirect: np.ndarray) -> dict:
    sd = scene.to_dict()
    lt = sd["light"]
    spacing = math.pi / (height * samples)
    render = {"samples_per_pixel_side": samples, "rays_per_pixel": samples * samples,
              "ray_spacing_rad": spacing, "shading": "Lambertian; direct light with hard shadows; "
              "indirect light as in light.ambient_model",
              "indirect_irradiance_up": [float(v) for v in np.asarray(indirect)[0].mean(axis=0)],
              "indirect_irradiance_down": [float(v) for v in np.asarray(indirect)[-1].mean(axis=0)]}
    if lt["type"] == "sun":
        r, peak, smooth = sun_prefilter(scene.light, spacing)
        render["sun_as_rendered"] = {
            "radius_rad": r, "peak_radiance": [float(v) for v in peak],
            "profile": "(1 − sin²θ/r²)² kernel, energy-conserving prefilter of the true disc"
                       if smooth else "uniform disc of the true radius and radiance",
            "note": "∫L dω over the rendered sun equals light.sun_irradiance"}
    doc = {
        "schema_version": SCHEMA_VERSION,
        "generator": "engine.synth.render_synthetic",
        "conventions": "docs/conventions.md (world y up, metres, floor y = 0; poses camera-to-world)",
        "seed": seed,
        "path": path,
        "path_info": path_info,
        "frames": frames,
        "fps": fps,
        "width": width,
        "height": height,
        "camera_height": float(scene.camera_height),
        "camera_height_note": "nominal height of the path centre line above the floor (m); "
                              "per-frame heights are the y of groundtruth.tum",
        "light": lt,
        "scene": sd,
        "tone": tone.to_dict(),
        "render": render,
        "video": {"file": "video.mp4", "codec": "h264", "crf": crf, "preset": "medium",
                  "pix_fmt": "yuv420p", "spherical_metadata": True},
        "env": {"folder": "env", "pattern": "frame_%06d.exr", "width": env_width,
                "height": env_width // 2, "dtype": "float32",
                "dtype_note": "float32, not half: the sun's pixel exceeds half-float's 65504",
                "frame": "camera (same orientation as the video frame); "
                         "rotate_equirect(env, R_wc.T) gives the world-aligned map",
                "content": "linear HDR radiance, area average of the frame's HDR render"
                           if env_width <= width else "linear HDR radiance, rendered at env size"},
        "points": {"file": "points.ply", "count": n_points,
                   "content": "box corners + random samples on exposed surfaces",
                   "colour": "sRGB-encoded albedo of the surface at the point"},
        "trajectory": {"file": "groundtruth.tum", "frame": "camera-to-world",
                       "timestamp": "frame / fps"},
    }
    return doc
