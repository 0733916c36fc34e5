"""Which way is up: the levelling policy of the light stage (``ground.json``).

Three witnesses of the world's up direction, in the SfM world frame:

- the **ground plane** (lighting.ground.fit_ground: RANSAC below the path, or the user's
  ``settings.ground_selection``); an automatic plane is trusted only when at least
  ``MIN_FLOOR_POINTS`` points lie on it — on the synthetic rooms planes resting on 20–26 points
  were 1.1–2.0° off, planes on 60 or more 0.1–0.4°, and a nearly static camera leaves 3 points
  (from ``MIN_HEIGHT_POINTS`` on, its points still give the camera height along the up chosen);
- the **vertical lines** of a few frames (lighting.vertical_lines.up_from_vertical_lines);
- the **cameras' own up axis** (mean over the clip; frame 0's when the camera tumbles, so that the
  other two are searched near the way the clip starts).

``settings.level`` picks one ("ground", "vertical_lines", "camera"); "auto" takes the plane when
it is trusted and the lines, where the video has them, agree within ``AGREE_DEG``; else the lines;
else the cameras. Every fallback and disagreement is a warning in ground.json and the report.
"""
from __future__ import annotations

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import Trajectory
from panocomp.engine.project import LEVEL_MODES
from panocomp.sfm.ground_plane import MIN_FLOOR_POINTS

AGREE_DEG = 2.0
TUMBLE_CONCENTRATION = 0.9     # |mean of the cameras' up axes| below this: the camera tumbles
LINE_FRAMES = 6
LINE_WIDTH = 1024
SELECTION_TILT_WARN_DEG = 20.0
MIN_HEIGHT_POINTS = 10         # an untrusted plane still gives the camera height along the chosen up


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(float(a @ b), -1.0, 1.0))))


def camera_up_prior(rotations: np.ndarray) -> tuple[np.ndarray, str | None]:
    """(up guess, warning or None): the cameras' mean up axis, or frame 0's when they tumble."""
    from .stabilise import mean_camera_up

    r = np.asarray(rotations, np.float64).reshape(-1, 3, 3)
    if float(np.linalg.norm(r[:, :, 1].mean(axis=0))) >= TUMBLE_CONCENTRATION:
        return mean_camera_up(r), None
    spread = np.degrees(np.arccos(np.clip(r[:, :, 1] @ (r[0, :, 1]), -1.0, 1.0))).max()
    return r[0, :, 1].copy(), (f"the camera's up axis turns by up to {spread:.0f}° over the clip: "
                               "up is searched near frame 0's orientation")


def up_from_video_lines(video, traj: Trajectory, up_guess: np.ndarray):
    """Vertical vanishing direction from ``LINE_FRAMES`` frames spread over the clip."""
    from panocomp.engine.video import VideoReader

    from .vertical_lines import up_from_vertical_lines

    n = len(traj)
    idx = np.unique(np.linspace(0, n - 1, min(LINE_FRAMES, n)).round().astype(int))
    with VideoReader(video) as probe:
        w0, h0 = probe.width, probe.height
    size = None if w0 <= LINE_WIDTH else (LINE_WIDTH, max(2, int(round(LINE_WIDTH * h0 / w0))))
    with VideoReader(video, size=size) as reader:
        imgs = [reader.read(int(i)) for i in idx]
    return up_from_vertical_lines(imgs, traj.rotations[idx], up_guess=up_guess)


def level_and_ground(traj: Trajectory, points: np.ndarray | None, cams: dict, settings,
                     video=None, where=None) -> tuple[np.ndarray, dict, list[str]]:
    """(up in the SfM world, ground.json document, warnings). ``points``: the sparse points, or
    None when there are none to level by. ``settings``: the project's
    (engine.project.Settings: level, ground_selection, camera_height_m); ``where``: the file its
    errors name (project.json)."""
    from .ground import fit_ground
    from .stabilise import levelling_rotation

    mode = settings.level
    selection = settings.ground_selection
    warnings: list[str] = []
    prior, note = camera_up_prior(traj.rotations)
    if note:
        warnings.append(note)
    doc: dict = {"schema_version": 1, "level": mode}

    ground, trusted = None, False
    if points is None:
        pass                          # no points at all (a bare video): nothing to fit, nothing to say
    elif cams.get("scale") == "none":
        warnings.append("rotation-only SfM result: no ground plane (no scale, no points)")
    elif mode != "camera" or selection is not None:
        try:
            ground = fit_ground(points, traj.centres, prior, selection=selection,
                                camera_height_m=settings.camera_height_m,
                                metric=cams.get("scale") == "metric")
        except InputError as exc:
            if selection is not None:
                raise InputError(f"settings.ground_selection: {exc.message}", where) from None
            warnings.append(f"ground plane: {exc.message}")
    if ground is not None:
        trusted = ground.source == "selection" or ground.inliers >= MIN_FLOOR_POINTS
        if not trusted:
            warnings.append(f"ground plane: only {ground.inliers} points lie on the plane found below "
                            f"the path (at least {MIN_FLOOR_POINTS} are needed to level by it)")

    lines_up, lines_info = None, None
    if video is not None and mode in ("auto", "vertical_lines"):
        try:
            lines_up, lines_info = up_from_video_lines(video, traj, prior)
        except InputError as exc:
            if mode == "vertical_lines":
                raise InputError(f"settings.level is 'vertical_lines' but {exc.message}",
                                 where) from None
            warnings.append(f"vertical lines: {exc.message}")
    elif mode == "vertical_lines":
        raise InputError("settings.level is 'vertical_lines' but the video is not available",
                         where)

    lines_text = None if lines_info is None else f"vertical lines ({lines_info['inliers']} of {lines_info['lines']})"
    if mode == "ground":
        if ground is None:
            raise InputError("settings.level is 'ground' but no ground plane was found; select "
                             "floor points (settings.ground_selection)", where)
        up, source = ground.normal, f"ground plane ({ground.source})"
    elif mode == "vertical_lines":
        up, source = lines_up, lines_text
    elif mode == "camera":
        up, source = prior, "camera up axis (settings.level = 'camera')"
    elif trusted and lines_up is not None:
        gap = _angle_deg(ground.normal, lines_up)
        if gap <= AGREE_DEG or ground.source == "selection":
            up, source = ground.normal, f"ground plane ({ground.source}); {lines_text} within {gap:.1f}°"
            if gap > AGREE_DEG:
                warnings.append(f"the selected floor points are tilted {gap:.1f}° from the video's "
                                "vertical lines: check the selection")
        else:
            up, source = lines_up, lines_text
            warnings.append(f"the ground plane ({ground.inliers} points) is tilted {gap:.1f}° from "
                            "the video's vertical lines: the horizon follows the lines (settings.level "
                            "= 'ground' levels by the plane)")
    elif trusted:
        up, source = ground.normal, f"ground plane ({ground.source})"
    elif lines_up is not None:
        up, source = lines_up, lines_text
    else:
        up, source = prior, "camera up axis (no trusted ground plane or vertical lines)"
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    if ground is not None and ground.source == "selection":
        tilt = _angle_deg(ground.normal, prior)
        if tilt > SELECTION_TILT_WARN_DEG:
            warnings.append(f"the selected plane is tilted {tilt:.0f}° from the cameras' up axis: "
                            "are the selected points on the floor?")

    height = floor = mpu = None
    if ground is not None and (trusted or mode == "ground" or ground.inliers >= MIN_HEIGHT_POINTS):
        floor = ground.floor_height_along(up)
        height = float(np.median(traj.centres @ up)) - floor
        if height > 0:
            mpu = ground.metres_per_unit_for(height)
        else:
            warnings.append("the floor is not below the camera path along the chosen up direction: "
                            "no camera height")
            height = floor = None
    lev = levelling_rotation(up)
    doc.update({
        "plane": None if ground is None else dict(ground.to_dict(), trusted=bool(trusted)),
        "vertical_lines": None if lines_info is None else dict(
            lines_info, up=[float(v) for v in lines_up]),
        "up": [float(v) for v in up], "up_source": source,
        "levelling": np.round(lev, 12).tolist(),
        "levelling_note": "x_levelled = levelling · x_sfm; rotations S = levelling · R_wc",
        "camera_height": height,
        "metres_per_unit": mpu,
        "floor_y_levelled": floor,
        "camera_up_mean": [float(v) for v in prior],
        "tilt_corrected_deg": _angle_deg(up, prior),
        "warnings": warnings,
    })
    return up, doc, warnings


__all__ = ["LEVEL_MODES", "MIN_FLOOR_POINTS", "camera_up_prior", "level_and_ground", "up_from_video_lines"]
