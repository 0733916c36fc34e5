"""The ``track`` stage of a project: tracking + SfM (sfm.pipeline.track_video) into
``cache/track/<key>/`` — trajectory.tum, cameras.json, points.ply, tracks.npz, report.json — and
``source.json``, the fingerprint of the video it was tracked from."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import Trajectory, read_tum
from panocomp.engine.io import read_ply, write_json
from panocomp.engine.progress import Progress

from .stage_inputs import (RUN_FIRST, SCHEMA_VERSION, TRACK_STAGE, StageResult, check_video, project_cache,
                           track_key, track_options)

SOURCE_FILE = "source.json"


def run_track(project, progress: Progress | None = None) -> StageResult:
    """Tracking + SfM into ``cache/track/<key>/`` (skipped when the entry exists)."""
    from panocomp.sfm.pipeline import track_video

    video = check_video(project)
    cache = project_cache(project)
    key = track_key(project, progress.sub("hashing") if progress else None)
    hit = cache.lookup(TRACK_STAGE, key)
    if hit is not None:
        return StageResult(TRACK_STAGE, key, hit, True)
    with cache.write(TRACK_STAGE, key) as tmp:
        rec = track_video(video, tmp, track_options(project), progress)
        record_track_source(cache, tmp, video)
    return StageResult(TRACK_STAGE, key, cache.lookup(TRACK_STAGE, key), False,
                       {"registered_frames": rec.report.get("registered_frames"),
                        "points": rec.report.get("points")})


def record_track_source(cache, entry: Path, video: Path) -> None:
    """Which video content a track entry was computed from (checked by find_track_result)."""
    write_json(entry / SOURCE_FILE, {"schema_version": SCHEMA_VERSION, "video": str(video),
                                     "fingerprint": cache.fingerprint(video)})


def find_track_result(project) -> tuple[str, Path]:
    """The track entry for the project's video: the current key's, else the newest entry tracked
    (with other settings) from a video of the same content — never one of a video that has since
    changed. InputError ("run `panocomp process PROJECT` first") when none."""
    video = check_video(project)
    cache = project_cache(project)
    key = track_key(project)
    hit = cache.lookup(TRACK_STAGE, key)
    if hit is not None:
        return key, hit
    current = cache.fingerprint(video)
    for k, path in cache.entries(TRACK_STAGE):
        try:
            src = json.loads((path / SOURCE_FILE).read_text("utf-8"))
            if src.get("fingerprint") == current:
                return k, path
        except (OSError, ValueError, TypeError, AttributeError):
            continue
    raise InputError(f"the video has no SfM results (camera path, points) yet: {RUN_FIRST}", project.root)


def load_track_result(path: Path) -> tuple[Trajectory, dict, np.ndarray]:
    """A track entry's camera path, cameras.json and points (N, 3)."""
    for name in ("trajectory.tum", "cameras.json", "points.ply"):
        if not (path / name).is_file():
            raise InputError(f"the SfM results lack {name}: {RUN_FIRST}", path)
    traj = read_tum(path / "trajectory.tum")
    cams = json.loads((path / "cameras.json").read_text("utf-8"))
    points, _colours = read_ply(path / "points.ply")
    return traj, cams, np.asarray(points, np.float64).reshape(-1, 3)


def video_trajectory(traj: Trajectory, cams: dict, n: int, fps: float, video) -> Trajectory:
    """One pose per video frame (timestamps frame/fps), interpolated where the SfM skipped frames."""
    from panocomp.lighting.stabilise import frame_rotations

    rots = frame_rotations(traj, n, fps, path=video)
    if len(traj) == n and int(cams.get("first_frame", 0)) == 0:
        centres = traj.centres
    else:
        centres = traj.interpolate(np.arange(n) / fps).centres
    return Trajectory(np.arange(n) / fps, rots, centres)
