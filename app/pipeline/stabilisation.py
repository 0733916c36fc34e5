"""Stabilising rotations for ``panocomp stabilise``: of a project (its light entry, else its SfM
results levelled now) or of a bare video with a camera path (no project)."""
from __future__ import annotations

import numpy as np

from panocomp.engine.geometry import Trajectory
from panocomp.engine.io import load_npz

from .light_stage import light_result
from .stage_inputs import check_video
from .track_stage import find_track_result, load_track_result, video_trajectory


def stabilisation_for_project(project) -> np.ndarray:
    """(N, 3, 3) stabilising rotations of the project's video: from the light entry when there is
    one, else computed from the SfM results (ground plane → up). InputError without SfM results."""
    from panocomp.engine.video import probe_video
    from panocomp.lighting.levelling import level_and_ground
    from panocomp.lighting.stabilise import stabilising_rotations

    entry = light_result(project)
    if entry is not None:
        return load_npz(entry / "stabilisation.npz")["rotations"]
    _, tpath = find_track_result(project)
    video = check_video(project)
    info = probe_video(video)
    raw_traj, cams, points = load_track_result(tpath)
    traj = video_trajectory(raw_traj, cams, info.frame_count, info.fps, video)
    up, _, _ = level_and_ground(traj, points, cams, project.settings, video, project.json_path)
    return stabilising_rotations(traj.rotations, up)


def stabilisation_for_video(video, trajectory: Trajectory, points=None, up=None) -> tuple[np.ndarray, str, list[str]]:
    """(N, 3, 3) stabilising rotations of a bare video (no project) from its camera path, the way
    up was chosen, and warnings. ``up`` (SfM world) levels as given; else the project's levelling
    policy (lighting/levelling.py) runs on ``points`` (PLY points, may be None) and the video's
    vertical lines, so a plane on a few points never tilts the horizon here either."""
    from panocomp.engine.project import Settings
    from panocomp.engine.video import probe_video
    from panocomp.lighting.levelling import level_and_ground
    from panocomp.lighting.stabilise import stabilising_rotations

    info = probe_video(video)
    traj = video_trajectory(trajectory, {"first_frame": 0}, info.frame_count, info.fps, video)
    if up is not None:
        return stabilising_rotations(traj.rotations, up), "--up", []
    pts = None if points is None else np.asarray(points, np.float64).reshape(-1, 3)
    up, doc, warnings = level_and_ground(traj, pts, {"scale": "relative"}, Settings(), video)
    return stabilising_rotations(traj.rotations, up), doc["up_source"], warnings
