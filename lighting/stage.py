"""The ``light`` and ``process`` stages of a project (``panocomp light`` / ``panocomp process``).

``run_process(project)`` runs every preprocessing stage, each skipped when its cache entry exists:

- ``track`` (tracking + SfM, sfm.pipeline.track_video) into ``cache/track/<key>/``,
  ``key = cache_key("track", track_params(project), [video (+ mask)])``;
- ``light`` into ``cache/light/<key>/``, ``key = cache_key("light", light_params(project),
  [video], upstream=[track key])``, holding

  ===========================  =================================================================
  ``ground.json``              ground plane (SfM world), up, camera height, metres per unit,
                               levelling rotation L, floor height in the levelled world
  ``stabilisation.npz``        ``rotations`` (N,3,3) S_i = L·R_wc,i (levelled world from camera),
                               ``sampling_rotations`` S_iᵀ (what the viewport shader multiplies a
                               world direction by), ``levelling`` L, ``up`` (SfM world)
  ``trajectory_levelled.tum``  the camera path in the levelled world (L·R_wc, L·c)
  ``probes/``                  probes.json, probe_XX.exr, probe_XX_ggx.npz (lighting.probes)
  ``lights.json``              key light(s), levelled world (estimated, or the user's): the
                               video's lights (lighting.key_light); a sun never in view from its
                               sunlit floor patch (lighting.sun_patch); a lamp's intensity from
                               the floor it lights (lighting.floor_falloff)
  ``report.json``              timings, sources, warnings
  ===========================  =================================================================

``run_light(project)`` alone needs the track entry (else: "run `panocomp process PROJECT` first").

Project settings read (``project.json`` → ``settings``, engine.project.Settings): ``working_width``,
``camera_height_m``, ``probe_segments``, ``nadir_mask_deg`` (probes, default 20),
``track_nadir_mask_deg`` (tracking, default 0), ``mask`` (user mask image, camera frame, white =
usable; relative to the project folder), ``ground_selection`` (indices into points.ply),
``lights`` (a list of user-placed lights: ``{"direction": [x, y, z], "intensity": …,
"angular_radius_deg": …, "kind": "sun"|"lamp"}`` in the levelled world — no estimation then),
``max_lights`` (default 1), ``probe_width`` (default 1024), ``itm_method`` (default "auto"),
``level`` (where up comes from: "auto", "ground", "vertical_lines", "camera"; lighting/levelling.py).
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from panocomp.engine.atomic import atomic_write_text
from panocomp.engine.errors import InputError
from panocomp.engine.geometry import Trajectory, read_tum, write_tum
from panocomp.engine.progress import Progress, report

from .levelling import level_and_ground
from .light_intensity import measure_intensities, probe_maps

TRACK_STAGE = "track"
LIGHT_STAGE = "light"
LIGHT_VERSION = 8            # bump when the light stage's outputs change meaning
SCHEMA_VERSION = 1
RUN_FIRST = "run `panocomp process PROJECT` first"
NOMINAL_POINT_DISTANCE_M = 3.0   # probe spacing without a floor: a room's points are ~3 m away
SOURCE_FILE = "source.json"  # in a track entry: the fingerprint of the video it was tracked from


@dataclass
class StageResult:
    stage: str
    key: str
    path: Path
    skipped: bool
    summary: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# parameters and keys


def _mask_path(project) -> Path | None:
    m = project.settings.mask
    if not m:
        return None
    p = project.resolve(str(m))
    if not p.is_file():
        raise InputError("mask image not found (settings.mask)", p)
    return p


def _probe_nadir_deg(project) -> float:
    from .probes import DEFAULT_NADIR_MASK_DEG

    v = project.settings.nadir_mask_deg
    return float(DEFAULT_NADIR_MASK_DEG if v is None else v)


def track_options(project):
    """The sfm.pipeline.TrackOptions ``panocomp process`` tracks the project's video with."""
    from panocomp.sfm.pipeline import DEFAULT_WORKING_WIDTH, TrackOptions

    s = project.settings
    mask = _mask_path(project)
    return TrackOptions(working_width=s.working_width or DEFAULT_WORKING_WIDTH,
                        camera_height=s.camera_height_m,
                        nadir_mask_deg=float(s.track_nadir_mask_deg),
                        mask_path=None if mask is None else str(mask), force=True)


def track_params(project) -> dict:
    """The params of the track stage's cache key (every option that changes its result)."""
    opts = track_options(project)
    return {"working_width": opts.working_width, "camera_height": opts.camera_height,
            "nadir_mask_deg": opts.nadir_mask_deg, "mask": opts.mask_path is not None,
            "tracking": opts.tracking.to_dict(), "sfm": opts.sfm.to_dict()}


def _track_inputs(project) -> list[Path]:
    mask = _mask_path(project)
    return [project.video_path] + ([mask] if mask is not None else [])


def _cache(project):
    from panocomp.engine.project import StageCache

    return StageCache(project.cache_dir)


def _check_video(project) -> Path:
    video = project.video_path
    if not video.is_file():
        raise InputError("the project's video is missing: put it back, or point \"video\" in "
                         "project.json at it", video)
    return video


def track_key(project, progress: Progress | None = None) -> str:
    _check_video(project)
    return _cache(project).key(TRACK_STAGE, track_params(project), _track_inputs(project),
                               progress=progress)


def light_params(project) -> dict:
    from .prefilter import DEFAULT_BASE_WIDTH, DEFAULT_LEVELS
    from .probes import DEFAULT_PROBE_WIDTH

    s = project.settings
    return {"version": LIGHT_VERSION, "probe_segments": s.probe_segments,
            "camera_height_m": s.camera_height_m,
            "nadir_mask_deg": _probe_nadir_deg(project),
            "mask": _mask_path(project) is not None,
            "ground_selection": s.ground_selection,
            "lights": s.lights,
            "max_lights": s.max_lights,
            "probe_width": s.probe_width or DEFAULT_PROBE_WIDTH,
            "itm_method": s.itm_method,
            "level": s.level,
            "itm_available": _itm_available(),
            "itm_resolved": _itm_resolved(s.itm_method),
            "ggx": [DEFAULT_LEVELS, DEFAULT_BASE_WIDTH]}


def _itm_resolved(method: str) -> str | None:
    """What ``auto`` runs now (the benchmark's winner changes with the model): part of the key."""
    if method != "auto" or not _itm_available():
        return method
    from panocomp.lighting.itm.api import resolve_auto

    return resolve_auto()


def _itm_available() -> bool:
    try:
        import panocomp.lighting.itm.api  # noqa: F401
    except ImportError:
        return False
    return True


def light_key(project, track: str, progress: Progress | None = None) -> str:
    return _cache(project).key(LIGHT_STAGE, light_params(project), _track_inputs(project),
                               upstream=[track], progress=progress)


LIGHTS_ONLY = ("lights", "max_lights")    # settings that change lights.json and nothing else


def probes_key(project, track: str) -> str:
    """What a light entry's probes depend on: its key's inputs less :data:`LIGHTS_ONLY`, so that
    placing or re-estimating lights reuses the probes (their inverse tone mapping is the slow part)."""
    params = {k: v for k, v in light_params(project).items() if k not in LIGHTS_ONLY}
    return _cache(project).key("probes", params, _track_inputs(project), upstream=[track])


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)            # cache files are never modified in place: sharing is safe
    except OSError:
        import shutil

        shutil.copy2(src, dst)


def _reuse_probes(cache, key: str, dest: Path) -> Path | None:
    """Copy (hard-link) the probes of a light entry with the same :func:`probes_key` into ``dest``."""
    import shutil

    for _, entry in cache.entries(LIGHT_STAGE):
        src = entry / "probes"
        if _read_report(entry).get("probes_key") != key or not (src / "probes.json").is_file():
            continue
        try:
            shutil.copytree(src, dest, copy_function=_link_or_copy)
        except OSError:
            shutil.rmtree(dest, ignore_errors=True)
            continue
        return entry
    return None


# --------------------------------------------------------------------------------------------
# the track stage


def run_track(project, progress: Progress | None = None) -> StageResult:
    """Tracking + SfM into ``cache/track/<key>/`` (skipped when the entry exists)."""
    from panocomp.sfm.pipeline import track_video

    video = _check_video(project)
    cache = _cache(project)
    key = track_key(project, progress.sub("hashing") if progress else None)
    hit = cache.lookup(TRACK_STAGE, key)
    if hit is not None:
        return StageResult(TRACK_STAGE, key, hit, True)
    with cache.write(TRACK_STAGE, key) as tmp:
        rec = track_video(video, tmp, track_options(project), progress)
        record_track_source(cache, tmp, video)
    hit = cache.lookup(TRACK_STAGE, key)
    return StageResult(TRACK_STAGE, key, hit, False,
                       {"registered_frames": rec.report.get("registered_frames"),
                        "points": rec.report.get("points")})


def record_track_source(cache, entry: Path, video: Path) -> None:
    """Which video content a track entry was computed from (checked by find_track_result)."""
    _write_json(entry / SOURCE_FILE, {"schema_version": SCHEMA_VERSION, "video": str(video),
                                      "fingerprint": cache.fingerprint(video)})


def find_track_result(project) -> tuple[str, Path]:
    """The track entry for the project's video: the current key's, else the newest entry tracked
    (with other settings) from a video of the same content — never one of a video that has since
    changed. InputError ("run `panocomp process PROJECT` first") when none."""
    video = _check_video(project)
    cache = _cache(project)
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


# --------------------------------------------------------------------------------------------
# the light stage


def _load_track(path: Path):
    from panocomp.engine.io import read_ply

    for name in ("trajectory.tum", "cameras.json", "points.ply"):
        if not (path / name).is_file():
            raise InputError(f"the SfM results lack {name}: {RUN_FIRST}", path)
    traj = read_tum(path / "trajectory.tum")
    cams = json.loads((path / "cameras.json").read_text("utf-8"))
    points, _colours = read_ply(path / "points.ply")
    return traj, cams, np.asarray(points, np.float64).reshape(-1, 3)


def _video_trajectory(traj: Trajectory, cams: dict, n: int, fps: float, video) -> Trajectory:
    """One pose per video frame (timestamps frame/fps), interpolated where the SfM skipped frames."""
    from .stabilise import frame_rotations

    rots = frame_rotations(traj, n, fps, path=video)
    if len(traj) == n and int(cams.get("first_frame", 0)) == 0:
        centres = traj.centres
    else:
        centres = traj.interpolate(np.arange(n) / fps).centres
    return Trajectory(np.arange(n) / fps, rots, centres)


def _user_lights(project, frame_size: tuple[int, int]):
    """The user's lights (settings.lights), with their pixel in a stabilised frame of ``frame_size``."""
    from .key_light import Light

    raw = project.settings.lights
    if raw is None:
        return None
    try:
        return [Light.from_dict(d, f"settings.lights[{i}]", frame_size) for i, d in enumerate(raw)]
    except InputError as exc:
        raise InputError(exc.message, project.json_path) from None


def _write_json(path: Path, doc: dict) -> None:
    atomic_write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")


def build_light_outputs(project, track_dir: Path, out: Path, progress: Progress | None = None,
                        probes_key: str | None = None) -> dict:
    """Everything of the light stage into ``out`` (a fresh folder); returns the report.
    ``probes_key``: reuse the probes of an entry that has it (only the lights differ)."""
    from panocomp.engine.io import save_npz
    from panocomp.engine.video import probe_video

    from .key_light import estimate_key_light_video
    from .probes import DEFAULT_PROBE_WIDTH, DEFAULT_SPACING_M, build_probes
    from .stabilise import levelling_rotation, viewport_sampling_rotation
    from .sun_patch import sun_through_window

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    video = _check_video(project)
    info = probe_video(video)
    raw_traj, cams, points = _load_track(track_dir)
    traj = _video_trajectory(raw_traj, cams, info.frame_count, info.fps, video)

    t = time.perf_counter()
    up, ground_doc, warnings = level_and_ground(traj, points, cams, project.settings, video, project.json_path)
    warnings = [f"video: {w}" for w in info.warnings] + warnings   # ground.json keeps its own
    lev = levelling_rotation(up)
    _write_json(out / "ground.json", ground_doc)
    timings["ground_s"] = time.perf_counter() - t

    s_rot = np.einsum("ij,njk->nik", lev, traj.rotations)
    centres = traj.centres @ lev.T
    save_npz(out / "stabilisation.npz", rotations=s_rot, sampling_rotations=viewport_sampling_rotation(s_rot),
             levelling=lev, up=up, timestamps=traj.timestamps)
    write_tum(out / "trajectory_levelled.tum", Trajectory(traj.timestamps, s_rot, centres),
              header="panocomp light: camera path in the levelled world (levelling · SfM world)")
    report(progress, 1, 4, "ground and stabilisation")

    t = time.perf_counter()
    mpu = ground_doc.get("metres_per_unit")
    scale = "camera_height_m and the ground plane" if mpu else None
    if mpu is None and ground_doc.get("camera_height"):
        mpu = 1.6 / float(ground_doc["camera_height"])   # nominal 1.6 m camera height
        scale = "assumed: a 1.6 m camera height"
        warnings.append("probe spacing assumes a 1.6 m camera height (set camera_height_m)")
    elif mpu is None and len(points) and cams.get("scale") != "none":
        # no floor to measure: the scene's points taken as NOMINAL_POINT_DISTANCE_M away
        dist = float(np.median(np.linalg.norm(points - traj.centres.mean(axis=0), axis=1)))
        if dist > 0 and np.isfinite(dist):
            mpu = NOMINAL_POINT_DISTANCE_M / dist
            scale = f"assumed: the scene's points {NOMINAL_POINT_DISTANCE_M:g} m away"
            warnings.append(f"probe spacing assumes the scene's points are about "
                            f"{NOMINAL_POINT_DISTANCE_M:g} m away (set camera_height_m)")
    spacing = DEFAULT_SPACING_M / mpu if mpu else DEFAULT_SPACING_M
    mask_path = _mask_path(project)
    user_mask = None
    if mask_path is not None:
        import cv2

        m = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise InputError("cannot read mask image (expected PNG/JPEG, white = usable)", mask_path)
        user_mask = m > 127
    probes_dir = out / "probes"
    reused = None if probes_key is None else _reuse_probes(_cache(project), probes_key, probes_dir)
    if reused is not None:
        from .probes import load_probes

        probes_doc = load_probes(probes_dir)
    else:
        probes_doc = build_probes(video, traj, probes_dir, n_segments=project.settings.probe_segments,
                                  nadir_mask_deg=_probe_nadir_deg(project),
                                  progress=progress.sub("probes") if progress else None, up=up,
                                  spacing=spacing, probe_width=project.settings.probe_width or DEFAULT_PROBE_WIDTH,
                                  user_mask=user_mask, itm_method=project.settings.itm_method,
                                  metres_per_unit=(mpu, scale) if mpu else None)
    timings["probes_s"] = time.perf_counter() - t
    report(progress, 3, 4, "key light")

    t = time.perf_counter()
    user = _user_lights(project, (info.width, info.height))
    if user is not None:
        lights, source = user, "user"
    else:
        lights = estimate_key_light_video(video, s_rot, centres, max_lights=project.settings.max_lights,
                                          progress=progress.sub("key light") if progress else None)
        maps = probe_maps(probes_dir, probes_doc)
        floor_y = ground_doc.get("floor_y_levelled")
        if not any(lt.kind == "sun" for lt in lights):
            # indoors the sun is seen, if at all, only from inside its beam: find its patch
            ceiling = float(np.percentile(points @ lev[1], 98)) if len(points) >= 30 else None
            sun = sun_through_window(maps, [pr["position"] for pr in probes_doc["probes"]], floor_y,
                                     float(probes_doc.get("nadir_mask_deg", 20.0)), (info.width, info.height),
                                     ceiling_y=ceiling)
            if sun is not None:
                lights = ([sun] + lights)[:project.settings.max_lights]
                warnings.append("the sun is not in view: its direction comes from the sunlit patch on the "
                                "floor and the window it comes through"
                                + (" (the patch is in the camera's highlights: its intensity is a lower bound)"
                                   if sun.saturated else ""))
        measure_intensities(lights, probes_dir, probes_doc, floor_y, maps)
        warnings += [f"the {lt.kind}: {note}" for lt in lights if (note := lt.direction_note())]
        source = "estimated" if lights else "none"
        if not lights:
            warnings.append("no dominant light visible in the video: place the light by hand")
    _write_json(out / "lights.json", {
        "schema_version": SCHEMA_VERSION, "source": source, "frame": "levelled world (ground.json)",
        "lights": [lt.to_dict() for lt in lights]})
    timings["key_light_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t0
    rep = {"schema_version": SCHEMA_VERSION, "stage": LIGHT_STAGE, "frames": info.frame_count,
           "up_source": ground_doc["up_source"], "probes": len(probes_doc["probes"]),
           "lights": len(lights), "lights_source": source, "itm": probes_doc["itm"],
           "probes_key": probes_key, "probes_reused_from": None if reused is None else reused.name,
           "timings_s": {k: round(v, 3) for k, v in timings.items()}, "warnings": warnings}
    _write_json(out / "report.json", rep)
    report(progress, 4, 4, "done")
    return rep


def run_light(project, progress: Progress | None = None, track: tuple[str, Path] | None = None) -> StageResult:
    """The light stage into ``cache/light/<key>/``; skipped when that entry exists."""
    if isinstance(project, (str, os.PathLike)):
        from panocomp.engine.project import load_project

        project = load_project(project)
    tkey, tpath = track if track is not None else find_track_result(project)
    cache = _cache(project)
    key = light_key(project, tkey)
    hit = cache.lookup(LIGHT_STAGE, key)
    if hit is not None:
        return StageResult(LIGHT_STAGE, key, hit, True, _read_report(hit))
    with cache.write(LIGHT_STAGE, key) as tmp:
        rep = build_light_outputs(project, tpath, tmp, progress, probes_key=probes_key(project, tkey))
    return StageResult(LIGHT_STAGE, key, cache.lookup(LIGHT_STAGE, key), False, rep)


def _read_report(path: Path) -> dict:
    try:
        return json.loads((path / "report.json").read_text("utf-8"))
    except (OSError, ValueError):
        return {}


def run_process(project, progress: Progress | None = None) -> list[StageResult]:
    """Every preprocessing stage in order (track, light), each skipped when its inputs are unchanged."""
    if isinstance(project, (str, os.PathLike)):
        from panocomp.engine.project import load_project

        project = load_project(project)
    tr = run_track(project, progress.sub("track") if progress else None)
    lt = run_light(project, progress.sub("light") if progress else None, track=(tr.key, tr.path))
    return [tr, lt]


def light_result(project) -> Path | None:
    """The light entry for the project's current inputs, or None (nothing run yet)."""
    try:
        tkey, _ = find_track_result(project)
    except InputError:
        return None
    return _cache(project).lookup(LIGHT_STAGE, light_key(project, tkey))


def stabilisation_for_project(project) -> np.ndarray:
    """(N, 3, 3) stabilising rotations of the project's video: from the light entry when there is
    one, else computed from the SfM results (ground plane → up). InputError without SfM results."""
    from panocomp.engine.io import load_npz
    from panocomp.engine.video import probe_video

    entry = light_result(project)
    if entry is not None:
        return load_npz(entry / "stabilisation.npz")["rotations"]
    _, tpath = find_track_result(project)
    video = _check_video(project)
    info = probe_video(video)
    raw_traj, cams, points = _load_track(tpath)
    traj = _video_trajectory(raw_traj, cams, info.frame_count, info.fps, video)
    up, _, _ = level_and_ground(traj, points, cams, project.settings, video, project.json_path)
    from .stabilise import stabilising_rotations

    return stabilising_rotations(traj.rotations, up)


def stabilisation_for_video(video, trajectory: Trajectory, points=None, up=None) -> tuple[np.ndarray, str, list[str]]:
    """(N, 3, 3) stabilising rotations of a bare video (no project) from its camera path, the way
    up was chosen, and warnings. ``up`` (SfM world) levels as given; else the project's levelling
    policy (lighting/levelling.py) runs on ``points`` (PLY points, may be None) and the video's
    vertical lines, so a plane on a few points never tilts the horizon here either."""
    from panocomp.engine.project.project_file import Settings
    from panocomp.engine.video import probe_video

    from .stabilise import stabilising_rotations

    info = probe_video(video)
    traj = _video_trajectory(trajectory, {"first_frame": 0}, info.frame_count, info.fps, video)
    if up is not None:
        return stabilising_rotations(traj.rotations, up), "--up", []
    pts = None if points is None else np.asarray(points, np.float64).reshape(-1, 3)
    up, doc, warnings = level_and_ground(traj, pts, {"scale": "relative"}, Settings(), video)
    return stabilising_rotations(traj.rotations, up), doc["up_source"], warnings


__all__ = ["run_process", "run_light", "run_track", "find_track_result", "track_params", "track_options",
           "light_params", "track_key", "light_key", "light_result", "stabilisation_for_project",
           "stabilisation_for_video",
           "level_and_ground", "build_light_outputs", "StageResult", "TRACK_STAGE", "LIGHT_STAGE"]
