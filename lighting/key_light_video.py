"""The key light of a video: the sun or a few lamps in world coordinates, from the lights of its frames.

:func:`estimate_key_light_video`: lighting.key_light on sampled frames (LDR, at reduced width),
directions rotated to the world by the stabilising rotations, then the direction supported by the
most frames and its median over them. A light whose direction moves with the camera (parallax) is
a lamp, triangulated from the camera centres; a fixed one is the sun. A lamp near a ceiling lights
a spot there that clips white too and is seen from more frames than the lamp: of two lamps close
in direction, the one whose clipped core fades out near the clip (``rim_level``) is taken for that
lit spot and goes after the sharp-edged emitter.
"""
from __future__ import annotations

import os

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import angular_distance, bearing_to_pixel, triangulate_point
from panocomp.engine.progress import Progress, report

from .key_light import emitters_first, estimate_key_light
from .light import Light
from .sphere import median_direction

MIN_SUPPORT_SHARE = 0.1       # share of the analysed frames a light must be seen in (≤ 3)
CLUSTER_DEG = 4.0             # a light's directions over the frames gather within this


def estimate_key_light_video(video, stabilising_rotations, centres=None, max_lights: int = 1,
                             max_frames: int = 30, work_width: int = 512,
                             progress: Progress | None = None) -> list[Light]:
    """Key light(s) of a video in world coordinates (levelled world of the rotations).

    ``video``: a path (decoded at ``work_width``) or a sequence of frames (LDR or HDR).
    ``stabilising_rotations``: (N, 3, 3) ``S_i`` (world-from-camera) per frame; ``centres`` (N, 3)
    the camera centres in the same world (used to tell a lamp from the sun and place it).
    Up to ``max_frames`` evenly spaced frames are analysed. Returns [] when no frame shows a light.
    """
    rots = np.asarray(stabilising_rotations, np.float64).reshape(-1, 3, 3)
    n = len(rots)
    idx = np.unique(np.linspace(0, n - 1, min(max_frames, n)).round().astype(int))
    per_frame: list[tuple[int, Light]] = []

    def analyse(i, frame):
        for lt in estimate_key_light(frame, max_lights=max(3, max_lights), rotation=rots[i],
                                     work_width=work_width, min_relative_energy=0.02):
            per_frame.append((i, lt))

    if isinstance(video, (str, os.PathLike)):
        from panocomp.engine.video import VideoReader

        with VideoReader(video) as probe:
            vw, vh = probe.width, probe.height
            if probe.frame_count != n:
                raise InputError(f"{n} rotations for a video of {probe.frame_count} frames", video)
        size = None
        if vw > work_width:
            size = (work_width, max(2, int(round(work_width * vh / vw))))
        with VideoReader(video, size=size) as reader:
            wanted = set(idx.tolist())
            done = 0
            for i, frame in reader.frames(0, int(idx[-1]) + 1):
                if i in wanted:
                    analyse(i, frame)
                    done += 1
                    report(progress, done, len(wanted), "key light")
    else:
        frames = list(video) if not isinstance(video, np.ndarray) else video
        if len(frames) != n:
            raise InputError(f"{n} rotations for {len(frames)} frames")
        for k, i in enumerate(idx):
            analyse(int(i), frames[int(i)])
            report(progress, k + 1, len(idx), "key light")
    if not per_frame:
        return []
    cams = None if centres is None else np.asarray(centres, np.float64).reshape(-1, 3)
    results: list[Light] = []
    remaining = list(per_frame)
    rng = np.random.default_rng(0)
    # a light must be seen in MIN_SUPPORT_SHARE of the frames analysed (at most 3, so that a sun
    # glimpsed through a window counts): one frame's blob is a flash, a reflection, noise
    min_support = max(1, min(3, int(np.ceil(MIN_SUPPORT_SHARE * len(idx)))))
    while remaining and len(results) < max_lights + 2:    # spares: a lit spot may hide a lamp
        dirs = np.array([lt.direction for _, lt in remaining])
        frame_of = np.array([i for i, _ in remaining])
        sun_sel, sun_dir = _sun_hypothesis(dirs, frame_of)
        lamp = None if cams is None else _lamp_hypothesis(dirs, frame_of, cams, rng)
        if max(len(sun_sel), 0 if lamp is None else len(lamp[0])) < min_support:
            break
        if lamp is not None and len(lamp[0]) > len(sun_sel):
            sel, pos = lamp
            rays = pos[None, :] - cams[frame_of[sel]]
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
            spread = float(np.degrees(np.median(angular_distance(dirs[sel], rays))))
            med = pos - cams.mean(axis=0)
            med /= np.linalg.norm(med)
            kind = "lamp"
        else:
            sel, pos, med, kind = sun_sel, None, sun_dir, "sun"
            spread = float(np.degrees(np.median(angular_distance(dirs[sel], med[None, :]))))
        lights_sel = [remaining[m][1] for m in sel]
        sw, sh = lights_sel[0].image_size
        pu, pv = bearing_to_pixel(med, sw, sh)
        light = Light(kind=kind if not results else "lamp", direction=med, pixel=(float(pu), float(pv)),
                      image_size=(sw, sh),
                      intensity=np.median(np.array([lt.intensity for lt in lights_sel]), axis=0),
                      angular_radius=float(np.median([lt.angular_radius for lt in lights_sel])),
                      solid_angle=float(np.median([lt.solid_angle for lt in lights_sel])),
                      peak=float(np.median([lt.peak for lt in lights_sel])),
                      background=float(np.median([lt.background for lt in lights_sel])),
                      saturated=any(lt.saturated for lt in lights_sel),
                      resolved=all(lt.resolved for lt in lights_sel), frame="world",
                      rim_level=float(np.median([lt.rim_level for lt in lights_sel])),
                      frames=len(sel), spread_deg=spread, position=pos,
                      frame_indices=[int(frame_of[m]) for m in sel])
        results.append(light)
        # drop this light's candidates: those chosen, and any within the gate of its direction
        gate = angular_distance(dirs, med[None, :]) < np.deg2rad(2 * CLUSTER_DEG)
        chosen = np.zeros(len(remaining), bool)
        chosen[sel] = True
        remaining = [remaining[m] for m in range(len(remaining))
                     if not chosen[m] and not (gate[m] and kind == "sun")]
    return emitters_first(results)[:max_lights]




def _one_per_frame(idx: np.ndarray, frame_of: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Of the candidate indices ``idx``, the one with the smallest ``err`` in each frame."""
    best: dict[int, int] = {}
    for m in idx:
        f = int(frame_of[m])
        if f not in best or err[m] < err[best[f]]:
            best[f] = int(m)
    return np.array(sorted(best.values()), dtype=int)


def _sun_hypothesis(dirs: np.ndarray, frame_of: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A fixed world direction: the candidate seen within CLUSTER_DEG in the most frames."""
    gate = np.deg2rad(CLUSTER_DEG)
    close = angular_distance(dirs[:, None, :], dirs[None, :, :]) < gate
    support = np.array([len(np.unique(frame_of[row])) for row in close])
    best = int(np.argmax(support))
    sel = _one_per_frame(np.flatnonzero(close[best]), frame_of, angular_distance(dirs, dirs[best][None, :]))
    med = median_direction(dirs[sel])
    # re-gather around the median (the seed was one noisy frame)
    err = angular_distance(dirs, med[None, :])
    sel = _one_per_frame(np.flatnonzero(err < gate), frame_of, err)
    if len(sel) == 0:
        sel = np.array([best])
    return sel, median_direction(dirs[sel])


def _lamp_hypothesis(dirs, frame_of, cams, rng, pairs: int = 300):
    """A point light at P (parallax): RANSAC over ray pairs from different frames."""
    frames = np.unique(frame_of)
    if len(frames) < 3:
        return None
    c = cams[frame_of]
    scale = float(np.max(np.linalg.norm(cams[frames] - cams[frames].mean(0), axis=1)))
    if scale <= 1e-9:
        return None
    gate = np.deg2rad(CLUSTER_DEG)
    best = (np.zeros(0, int), None)
    a = rng.integers(0, len(dirs), pairs)
    b = rng.integers(0, len(dirs), pairs)
    for i, j in zip(a, b):
        if frame_of[i] == frame_of[j] or np.linalg.norm(c[i] - c[j]) < 0.05 * scale:
            continue
        p = triangulate_point(c[[i, j]], dirs[[i, j]])
        if p is None or (p - c[i]) @ dirs[i] <= 0 or (p - c[j]) @ dirs[j] <= 0:
            continue
        if np.linalg.norm(p - cams[frames].mean(0)) > 50 * scale:
            continue                      # at "infinity": that is the sun hypothesis
        pred = p[None, :] - c
        pred /= np.maximum(np.linalg.norm(pred, axis=1, keepdims=True), 1e-12)
        err = angular_distance(dirs, pred)
        sel = _one_per_frame(np.flatnonzero(err < gate), frame_of, err)
        if len(sel) > len(best[0]):
            best = (sel, p)
    sel, p = best
    if p is None or len(sel) < 3:
        return None
    p2 = triangulate_point(c[sel], dirs[sel])
    return sel, (p if p2 is None else p2)


__all__ = ["estimate_key_light_video", "MIN_SUPPORT_SHARE", "CLUSTER_DEG"]
