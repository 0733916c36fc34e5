"""The ``track`` stage: video → tracks → camera path, points and a report, written atomically.

The CLI (`panocomp track`) and the editor's project pipeline both call :func:`track_video`.
The video is decoded once at the working resolution, in a background thread that the tracker
follows (:mod:`sfm.decoding`); grey frames are kept for the tracker and a quarter-size colour copy
for point colours. The keyframe-pair points' image matching (OpenCV) runs in a second thread
beside the solve (numpy), from the keyframes' first poses; their triangulation waits for the
final ones (:class:`_PairMatching`).
"""
from __future__ import annotations

import json
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from panocomp.engine.atomic import atomic_write_text
from panocomp.engine.errors import InputError
from panocomp.engine.geometry import rotation_angle, write_tum
from panocomp.engine.io import json_safe, read_mask, write_ply
from panocomp.engine.progress import Progress

from .decoding import COLOUR_DOWNSAMPLE, DecodingFrames
from .densify import keyframe_pairs, match_keyframe_pairs, triangulate_keyframe_pairs
from .full_resolution import full_every, refine_full_resolution
from .loop_closure import relink_tracks
from .ground_plane import MIN_FLOOR_POINTS, fit_ground_plane
from .params import TrackOptions
from .reconstruct import Reconstruction, reconstruct
from .tracking import track_frames
from .tracks import Tracks


def working_size(width: int, height: int, working_width: int | None) -> tuple[int, int]:
    if working_width is None or working_width >= width:
        w = width - width % 2
    else:
        w = max(64, int(working_width) - int(working_width) % 2)
    h = int(round(w * height / width))
    return w, h + h % 2


def build_mask(width: int, height: int, nadir_deg: float, mask_path: str | None) -> np.ndarray | None:
    mask = None
    if mask_path:
        import cv2

        img = read_mask(mask_path)
        aspect = img.shape[1] / img.shape[0]
        if abs(aspect - width / height) > 0.05:
            raise InputError(f"mask is {img.shape[1]}×{img.shape[0]}, not the video's aspect "
                             f"{width}×{height}", mask_path)
        mask = cv2.resize(img.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST) > 0
    if nadir_deg > 0:
        rows = np.arange(height) + 0.5
        lat = 90.0 - 180.0 * rows / height
        cap = lat < -90.0 + nadir_deg
        m = np.broadcast_to(~cap[:, None], (height, width))
        mask = m.copy() if mask is None else (mask & m)
    return mask


def point_colours(tracks: Tracks, point_tracks: np.ndarray, small: np.ndarray) -> np.ndarray:
    """Colour of each point at its track's first observation."""
    if len(point_tracks) == 0:
        return np.zeros((0, 3), np.uint8)
    order = np.lexsort((tracks.frame, tracks.track))
    tr = tracks.track[order]
    first = order[np.searchsorted(tr, point_tracks)]
    f = tracks.frame[first]
    h, w = small.shape[1:3]
    x = np.clip((tracks.u[first] / COLOUR_DOWNSAMPLE).astype(int), 0, w - 1)
    y = np.clip((tracks.v[first] / COLOUR_DOWNSAMPLE).astype(int), 0, h - 1)
    return small[f, y, x]


PAIR_PRIOR_TOLERANCE_DEG = 0.5
"""A keyframe pair matched from the keyframes' first poses is matched again from the final ones
when its relative rotation changed by more than this (KLT starts where the rotation puts a
corner: a start a few pixels off finds the same corner, but no longer the same digits)."""


class _PairMatching:
    """The keyframe-pair matching of :func:`sfm.densify.keyframe_pair_points` in a thread,
    started from the keyframes' first poses (``reconstruct``'s ``on_keyframe_poses``) while the
    solve goes on: it is OpenCV work (the GIL released), the solve is numpy on one core."""

    def __init__(self, grey, features: int):
        self.grey, self.features = grey, features
        self.pairs: list = []
        self.priors: list = []
        self.matches: list = []
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.matched_again = 0

    def start(self, keyframes, rotations) -> None:
        slot = {int(k): i for i, k in enumerate(keyframes)}
        self.pairs = keyframe_pairs(keyframes, np.ones(int(np.max(keyframes)) + 1, bool))
        self.priors = [rotations[slot[b]].T @ rotations[slot[a]] for a, b in self.pairs]
        self._thread = threading.Thread(target=self._run, name="panocomp-keyframe-pairs", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.matches = match_keyframe_pairs(self.grey, self.pairs, self.priors, self.features)
        except BaseException as exc:   # raised in the caller
            self._error = exc

    def points(self, keyframes, registered, rotations, centres, small):
        """Points and colours from the final poses; pairs the thread did not match, or matched
        from a rotation more than ``PAIR_PRIOR_TOLERANCE_DEG`` off the final one, matched here."""
        if self._thread is not None:
            self._thread.join()
            if self._error is not None:
                raise self._error
        started = dict(zip(self.pairs, self.priors))
        found = {(m.a, m.b): m for m in self.matches}
        matches, again, priors = [], [], []
        for a, b in keyframe_pairs(keyframes, registered):
            final = rotations[b].T @ rotations[a]
            prior = started.get((a, b))
            if prior is not None and np.rad2deg(rotation_angle(prior.T @ final)) <= PAIR_PRIOR_TOLERANCE_DEG:
                if (a, b) in found:
                    matches.append(found[(a, b)])
            else:
                again.append((a, b))
                priors.append(final)
        matches += match_keyframe_pairs(self.grey, again, priors, self.features)
        self.matched_again = len(again)
        matches.sort(key=lambda m: m.a)
        return triangulate_keyframe_pairs(matches, rotations, centres, small, COLOUR_DOWNSAMPLE)


def apply_metric_scale(rec: Reconstruction, camera_height: float | None, camera_up: np.ndarray):
    """Fit the ground plane; with a known camera height, scale the result to metres."""
    if len(rec.points) < 3 or rec.rotation_only:
        return None, 1.0
    try:
        plane = fit_ground_plane(rec.points, rec.trajectory.centres, camera_up)
    except InputError as exc:
        rec.report["warnings"].append(f"ground plane: {exc}")
        return None, 1.0
    scale = 1.0
    if camera_height is not None:
        if int(plane.inliers.sum()) < MIN_FLOOR_POINTS:
            rec.report["warnings"].append(f"ground plane: only {int(plane.inliers.sum())} points lie on "
                                          "it: too few to measure the camera height; scale left unknown")
            return plane, 1.0
        if plane.camera_height <= 0:
            rec.report["warnings"].append("ground plane is not below the cameras: scale left unknown")
            return plane, 1.0
        scale = camera_height / plane.camera_height
        rec.trajectory.centres = rec.trajectory.centres * scale
        rec.points = rec.points * scale
        plane.offset *= scale
        plane.camera_height = camera_height
        rec.scale_kind = "metric"
    return plane, scale


def track_video(video: str | os.PathLike, out_dir: str | os.PathLike, options: TrackOptions | None = None,
                progress: Progress | None = None) -> Reconstruction:
    """Run tracking and SfM on ``video`` and write the results into ``out_dir``.

    numpy's BLAS runs on one thread meanwhile: the solve's products are too small for a second
    BLAS thread to pay, and it spins on the core the decoder and the keyframe-pair matching use
    (7–9 % less wall time for the track stage on the 1920 benchmark clips, results the same:
    bench/results/sfm_speed.md)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _track_video(video, out_dir, options, progress)


def _track_video(video, out_dir, options: TrackOptions | None, progress: Progress | None) -> Reconstruction:
    from panocomp.engine.video import check_projection, probe_video

    opts = options or TrackOptions()
    out = Path(out_dir)
    timings = {}
    t0 = time.perf_counter()
    info = probe_video(video)
    check_projection(info, force=opts.force)
    size = working_size(info.width, info.height, opts.working_width)
    mask = build_mask(size[0], size[1], opts.nadir_mask_deg, opts.mask_path)
    # decoding runs in a background thread, overlapped with the forward tracking pass
    n_est = (opts.stop if opts.stop is not None else info.frame_count) - opts.start
    every = full_every(max(n_est, 1), info.width, info.height, opts.tracking.full_res_budget_mb) \
        if opts.tracking.full_res else 0
    with DecodingFrames(video, size, opts.start, opts.stop, progress, full_every=every) as frames:
        t1 = time.perf_counter()
        tracks = track_frames(frames, opts.tracking, mask, progress.sub("tracking") if progress else None)
        frames.wait()
        timings["tracking_s"] = time.perf_counter() - t1   # includes what decoding did not hide
        if frames.is_blank():
            raise InputError("the video is blank (constant colour): nothing to track", video)
        if frames.full_every:
            t_full = time.perf_counter()
            tracks, full_report = refine_full_resolution(tracks, frames.full, opts.tracking)
            full_report["every"] = frames.full_every
            timings["full_resolution_s"] = time.perf_counter() - t_full
            frames.full = []
        else:
            full_report = {"frames": 0, "note": "the video is not larger than the working size"
                           if opts.tracking.full_res else "off"}
        t_loop = time.perf_counter()
        tracks, loop_report = relink_tracks(tracks, frames.grey, opts.sfm.loop, opts.sfm.two_view,
                                            progress.sub("loop closure") if progress else None)
        timings["loop_closure_s"] = time.perf_counter() - t_loop
        small, fps = frames.small, frames.fps

    t2 = time.perf_counter()
    n = len(small)
    pairs = _PairMatching(frames.grey, opts.tracking.features_for(*size)) if opts.sfm.keyframe_points else None
    rec = reconstruct(tracks.frame, tracks.track, tracks.bearings(), n, fps, opts.sfm,
                      progress.sub("structure from motion") if progress else None,
                      on_keyframe_poses=pairs.start if pairs is not None else None)
    rec.trajectory.timestamps = (np.arange(n) + opts.start) / fps
    timings["sfm_s"] = time.perf_counter() - t2
    colours = point_colours(tracks, rec.point_tracks, small)
    if opts.sfm.keyframe_points and not rec.rotation_only:
        t3 = time.perf_counter()
        extra, extra_colours = pairs.points(rec.keyframes, rec.registered, rec.trajectory.rotations,
                                            rec.trajectory.centres, small)
        rec.points = np.vstack([rec.points, extra])
        rec.point_tracks = np.concatenate([rec.point_tracks, np.full(len(extra), -1, np.int64)])
        colours = np.vstack([colours, extra_colours])
        rec.report["points_keyframe_pairs"] = int(len(extra))
        rec.report["keyframe_pairs_matched_after_the_solve"] = pairs.matched_again
        rec.report["points"] = int(len(rec.points))
        timings["keyframe_points_s"] = time.perf_counter() - t3
    camera_up = np.mean(rec.trajectory.rotations[:, :, 1], axis=0)
    plane, scale = apply_metric_scale(rec, opts.camera_height, camera_up)
    timings["total_s"] = time.perf_counter() - t0

    deg_to_px = size[0] / 360.0
    rep = dict(rec.report)
    rep["warnings"] = [f"video: {w}" for w in info.warnings] + list(rep.get("warnings", []))
    rep["timings_s"] = {**{k: round(v, 3) for k, v in timings.items()}, "sfm_detail": rec.report["timings_s"]}
    rep["video"] = {"path": str(video), "width": info.width, "height": info.height, "fps": fps,
                    "frames_tracked": n, "first_frame": opts.start}
    rep["working_size"] = list(size)
    rep["tracking"] = tracks.stats()
    rep["loop_closure"] = loop_report
    rep["tracking_breaks"] = tracks.breaks or {"cuts": [], "reacquired": []}
    rep["tracking_breaks_note"] = ("cuts: frames where most tracks failed at once; reacquired: the features "
                                   "live before a cut found again (sfm.reacquire), joining the pieces; "
                                   "breaks: what the reconstruction joined or could not join")
    rep["full_resolution"] = full_report
    err = rep["reprojection_error_deg"]
    rep["reprojection_error_px"] = {k: (None if v is None else v * deg_to_px) for k, v in err.items()}
    rep["reprojection_error_px_note"] = "pixels of the working resolution (working_size)"
    rep["reprojection_error_video_px"] = {k: (None if v is None else v * info.width / 360.0)
                                          for k, v in err.items()}
    rep["scale"] = {"metric": "metres (from --camera-height)",
                    "first_baseline": "unknown: unit = first keyframe baseline",
                    "none": "none: rotation only"}[rec.scale_kind]
    rep["ground_plane"] = None if plane is None else plane.to_dict()
    rep["parameters"] = {"tracking": opts.tracking.to_dict(), "sfm": opts.sfm.to_dict(),
                         "working_width": opts.working_width, "nadir_mask_deg": opts.nadir_mask_deg}
    rec.report = rep

    cameras = {
        "schema_version": 1,
        "conventions": "docs/conventions.md: camera-to-world, x right, y up, camera looks along -z",
        "video": str(video),
        "fps": fps,
        "first_frame": opts.start,
        "frames": n,
        "working_size": list(size),
        "scale": rec.scale_kind,
        "metres_per_unit": scale if rec.scale_kind == "metric" else None,
        "keyframes": rec.keyframes.tolist(),
        "unregistered_frames": np.flatnonzero(~rec.registered).tolist(),
        "ground_plane": rep["ground_plane"],
    }
    out.mkdir(parents=True, exist_ok=True)
    # atomic writes (each waits for the disk twice, fsync of the file and the folder) at once, so
    # the waits overlap instead of adding up; report.json last, once the others are there
    writes = [lambda: write_tum(out / "trajectory.tum", rec.trajectory,
                                header=f"panocomp track {Path(video).name}; scale: {rep['scale']}"),
              lambda: write_ply(out / "points.ply", rec.points, colours),
              lambda: tracks.save(out / "tracks.npz"),
              lambda: atomic_write_text(out / "cameras.json", json.dumps(cameras, indent=2))]
    with ThreadPoolExecutor(len(writes), thread_name_prefix="panocomp-write") as pool:
        for job in [pool.submit(w) for w in writes]:
            job.result()
    atomic_write_text(out / "report.json", json.dumps(json_safe(rep), indent=2))
    return rec


__all__ = ["track_video", "working_size"]
