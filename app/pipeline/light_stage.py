"""The ``light`` stage of a project into ``cache/light/<key>/``:

===========================  =================================================================
``ground.json``              ground plane (SfM world), up, camera height, metres per unit,
                             levelling rotation L, floor height in the levelled world
``stabilisation.npz``        ``rotations`` (N,3,3) S_i = L·R_wc,i (levelled world from camera),
                             ``sampling_rotations`` S_iᵀ (what the viewport shader multiplies a
                             world direction by), ``levelling`` L, ``up`` (SfM world), ``timestamps``
``trajectory_levelled.tum``  the camera path in the levelled world (L·R_wc, L·c)
``probes/``                  probes.json, probe_XX.exr, probe_XX_ggx.npz (lighting.probes)
``lights.json``              key light(s), levelled world: the user's (settings.lights) or those of
                             the shot (lighting.scene_lights)
``report.json``              timings, sources, warnings, ``probes_key``, ``hdri`` (settings.hdri:
                             its rotation, exposure scales and alignment residual, else null)
===========================  =================================================================

It needs the track entry (else: "run `panocomp process PROJECT` first"). An entry whose probes
an earlier entry already built (same :func:`probes_key`: only the lights differ) hard-links them.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError
from panocomp.engine.geometry import Trajectory, write_tum
from panocomp.engine.io import read_mask, save_npz, write_json
from panocomp.engine.progress import Progress, report

from .stage_inputs import (LIGHT_STAGE, SCHEMA_VERSION, StageResult, camera_response, check_video, hdri_path,
                           light_key, mask_path, probe_nadir_deg, probes_key, project_cache)
from .track_stage import find_track_result, load_track_result, video_trajectory

NOMINAL_CAMERA_HEIGHT_M = 1.6    # a hand-held or tripod 360° camera: the scale without camera_height_m
NOMINAL_POINT_DISTANCE_M = 3.0   # without a floor either: a room's points are about 3 m away
HDRI_WEAK_RESIDUAL = 0.5         # settings.hdri: 1 − edge correlation above this earns a warning


def assumed_metres_per_unit(ground_doc: dict, points: np.ndarray, centres: np.ndarray,
                            cams: dict) -> tuple[float | None, str | None, str | None]:
    """Metres per SfM unit for spacing the probes: measured (camera_height_m and the ground plane),
    else assumed from a nominal camera height over the plane, else from the scene points' nominal
    distance. Returns (scale or None, where it comes from, the warning an assumption deserves)."""
    mpu = ground_doc.get("metres_per_unit")
    if mpu:
        return mpu, "camera_height_m and the ground plane", None
    if ground_doc.get("camera_height"):
        return (NOMINAL_CAMERA_HEIGHT_M / float(ground_doc["camera_height"]),
                f"assumed: a {NOMINAL_CAMERA_HEIGHT_M:g} m camera height",
                f"probe spacing assumes a {NOMINAL_CAMERA_HEIGHT_M:g} m camera height (set camera_height_m)")
    if len(points) and cams.get("scale") != "none":
        dist = float(np.median(np.linalg.norm(points - centres.mean(axis=0), axis=1)))
        if dist > 0 and np.isfinite(dist):
            return (NOMINAL_POINT_DISTANCE_M / dist,
                    f"assumed: the scene's points {NOMINAL_POINT_DISTANCE_M:g} m away",
                    f"probe spacing assumes the scene's points are about {NOMINAL_POINT_DISTANCE_M:g} m "
                    "away (set camera_height_m)")
    return None, None, None


def user_lights(project, frame_size: tuple[int, int]):
    """The user's lights (settings.lights), with their pixel in a stabilised frame of ``frame_size``."""
    from panocomp.lighting.light import Light

    raw = project.settings.lights
    if raw is None:
        return None
    try:
        return [Light.from_dict(d, f"settings.lights[{i}]", frame_size) for i, d in enumerate(raw)]
    except InputError as exc:
        raise InputError(exc.message, project.json_path) from None


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)            # cache files are never modified in place: sharing is safe
    except OSError:
        shutil.copy2(src, dst)


def reuse_probes(cache, key: str, dest: Path) -> Path | None:
    """Hard-link the probes of a light entry with the same :func:`probes_key` into ``dest``;
    returns that entry, or None when there is none."""
    for _, entry in cache.entries(LIGHT_STAGE):
        src = entry / "probes"
        if read_report(entry).get("probes_key") != key or not (src / "probes.json").is_file():
            continue
        try:
            shutil.copytree(src, dest, copy_function=_link_or_copy)
        except OSError:
            shutil.rmtree(dest, ignore_errors=True)
            continue
        return entry
    return None


def read_report(entry: Path) -> dict:
    """An entry's report.json ({} when it has none)."""
    try:
        return json.loads((entry / "report.json").read_text("utf-8"))
    except (OSError, ValueError):
        return {}


def read_entry_json(path: Path) -> dict:
    """A JSON file of a light entry (ground.json, lights.json), or one line saying what to do."""
    try:
        return json.loads(path.read_text("utf-8"))
    except FileNotFoundError:
        raise InputError("missing: run `panocomp process PROJECT` first", path) from None
    except ValueError as exc:
        raise InputError(f"not valid JSON ({exc})", path) from None


def build_light_outputs(project, track_dir: Path, out: Path, progress: Progress | None = None,
                        probes_key: str | None = None) -> dict:
    """Everything of the light stage into ``out`` (a fresh folder); returns the report.
    ``probes_key``: reuse the probes of an entry that has it (only the lights differ)."""
    from panocomp.engine.video import probe_video
    from panocomp.lighting.levelling import level_and_ground
    from panocomp.lighting.probes import DEFAULT_PROBE_WIDTH, DEFAULT_SPACING_M, build_probes, load_probes
    from panocomp.lighting.scene_lights import estimate_scene_lights
    from panocomp.lighting.stabilise import levelling_rotation, viewport_sampling_rotation

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    settings = project.settings
    video = check_video(project)
    info = probe_video(video)
    raw_traj, cams, points = load_track_result(track_dir)
    traj = video_trajectory(raw_traj, cams, info.frame_count, info.fps, video)

    t = time.perf_counter()
    up, ground_doc, warnings = level_and_ground(traj, points, cams, settings, video, project.json_path)
    warnings = [f"video: {w}" for w in info.warnings] + warnings   # ground.json keeps its own
    lev = levelling_rotation(up)
    write_json(out / "ground.json", ground_doc)
    timings["ground_s"] = time.perf_counter() - t

    s_rot = np.einsum("ij,njk->nik", lev, traj.rotations)
    centres = traj.centres @ lev.T
    save_npz(out / "stabilisation.npz", rotations=s_rot, sampling_rotations=viewport_sampling_rotation(s_rot),
             levelling=lev, up=up, timestamps=traj.timestamps)
    write_tum(out / "trajectory_levelled.tum", Trajectory(traj.timestamps, s_rot, centres),
              header="panocomp light: camera path in the levelled world (levelling · SfM world)")
    report(progress, 1, 4, "ground and stabilisation")

    t = time.perf_counter()
    mpu, scale, scale_warning = assumed_metres_per_unit(ground_doc, points, traj.centres, cams)
    warnings += [scale_warning] if scale_warning else []
    mask = mask_path(project)
    hdri = hdri_path(project)
    response = camera_response(project)
    probes_dir = out / "probes"
    reused = None if probes_key is None else reuse_probes(project_cache(project), probes_key, probes_dir)
    if reused is not None:
        probes_doc = load_probes(probes_dir)
    else:
        probes_doc = build_probes(video, traj, probes_dir, n_segments=settings.probe_segments,
                                  nadir_mask_deg=probe_nadir_deg(project),
                                  progress=progress.sub("probes") if progress else None, up=up,
                                  spacing=DEFAULT_SPACING_M / mpu if mpu else DEFAULT_SPACING_M,
                                  probe_width=settings.probe_width or DEFAULT_PROBE_WIDTH,
                                  user_mask=None if mask is None else read_mask(mask),
                                  itm_method="gamma" if hdri else settings.itm_method,
                                  metres_per_unit=(mpu, scale) if mpu else None, response=response)
        if hdri is not None:          # the user's HDRI replaces the recovered HDR of every probe
            from panocomp.lighting.hdri_probes import replace_probe_maps

            replace_probe_maps(video, probes_dir, hdri, probe_nadir_deg(project),
                               None if mask is None else read_mask(mask), response=response)
            probes_doc = load_probes(probes_dir)
    hdri_report = probes_doc.get("hdri")
    if hdri_report and hdri_report["residual"] > HDRI_WEAK_RESIDUAL:
        warnings.append(f"the HDRI matches the video only loosely (alignment residual "
                        f"{hdri_report['residual']:.2f}): check its rotation in the probes")
    timings["probes_s"] = time.perf_counter() - t
    report(progress, 3, 4, "key light")

    t = time.perf_counter()
    lights = user_lights(project, (info.width, info.height))
    if lights is not None:
        source = "user"
    else:
        ceiling = float(np.percentile(points @ lev[1], 98)) if len(points) >= 30 else None
        lights, light_warnings = estimate_scene_lights(
            video, s_rot, centres, probes_dir, probes_doc, ground_doc.get("floor_y_levelled"), ceiling,
            (info.width, info.height), settings.max_lights, progress.sub("key light") if progress else None)
        warnings += light_warnings
        source = "estimated" if lights else "none"
    write_json(out / "lights.json", {
        "schema_version": SCHEMA_VERSION, "source": source, "frame": "levelled world (ground.json)",
        "lights": [lt.to_dict() for lt in lights]})
    timings["key_light_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t0
    rep = {"schema_version": SCHEMA_VERSION, "stage": LIGHT_STAGE, "frames": info.frame_count,
           "up_source": ground_doc["up_source"], "probes": len(probes_doc["probes"]),
           "lights": len(lights), "lights_source": source, "itm": probes_doc["itm"], "hdri": hdri_report,
           "probes_key": probes_key, "probes_reused_from": None if reused is None else reused.name,
           "timings_s": {k: round(v, 3) for k, v in timings.items()}, "warnings": warnings}
    write_json(out / "report.json", rep)
    report(progress, 4, 4, "done")
    return rep


def run_light(project, progress: Progress | None = None, track: tuple[str, Path] | None = None) -> StageResult:
    """The light stage into ``cache/light/<key>/``; skipped when that entry exists."""
    tkey, tpath = track if track is not None else find_track_result(project)
    cache = project_cache(project)
    key = light_key(project, tkey)
    hit = cache.lookup(LIGHT_STAGE, key)
    if hit is not None:
        return StageResult(LIGHT_STAGE, key, hit, True, read_report(hit))
    with cache.write(LIGHT_STAGE, key) as tmp:
        rep = build_light_outputs(project, tpath, tmp, progress, probes_key=probes_key(project, tkey))
    return StageResult(LIGHT_STAGE, key, cache.lookup(LIGHT_STAGE, key), False, rep)


def light_result(project) -> Path | None:
    """The light entry for the project's current inputs, or None (nothing run yet)."""
    try:
        tkey, _ = find_track_result(project)
    except InputError:
        return None
    return project_cache(project).lookup(LIGHT_STAGE, light_key(project, tkey))
